//! The safety supervisor: every cycle, before anything moves, it checks the sensor
//! sample and the next setpoint, and names the first thing that is wrong. A stop it
//! returns ends the trial: the caller sends the robot a stop and commands nothing more.

use core::fmt;

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};
use shared::admittance::{AdmittanceError, LawConfigError};
use shared::ati::session::SessionError;
use shared::frames::{Sensor, Wrench};

use crate::stream_motion::RobotFault;

/// The newest sensor sample as the controller receives it: bias removed, sensor frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSample {
    /// N and N·m, bias removed.
    pub wrench: Wrench<Sensor>,
    /// How long ago it was taken, µs.
    pub age_us: u64,
    /// The sensor's status word (0 when clean).
    pub status: u16,
}

/// A failed poll of the sensor, its bus error reduced to `embedded-can`'s kind so that
/// one type serves every bus (SocketCAN, the virtual cell's in-process bus).
pub type PollError = SessionError<embedded_can::ErrorKind>;

/// Why the sensor has no sample to give.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SensorFault {
    /// No sample since the trial started (or the poller stopped).
    #[error("no sensor sample yet (or the poller has stopped)")]
    Silent,
    /// The newest poll failed (timeout, missing second frame, bus error ...).
    #[error("sensor poll failed: {0}")]
    Poll(#[from] PollError),
}

/// Why the admittance law gave no command.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LawError {
    /// The feed schedule's speed for this depth is not a valid feed law.
    #[error("feed schedule: {0}")]
    FeedSchedule(#[source] LawConfigError),
    /// The law refused the wrench or the time step.
    #[error(transparent)]
    Step(#[from] AdmittanceError),
}

/// Why an insertion could not be set up.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SetupError {
    /// The feed law or the twist limits are unusable: fix them in the settings.
    #[error("admittance law: {0}")]
    Law(#[from] LawConfigError),
    /// A setting that must be positive and finite is not.
    #[error("{0} must be positive and finite")]
    Setting(&'static str),
    /// The robot is not where the trial is configured to start.
    #[error("{0}")]
    StartPose(#[from] StartPoseError),
}

/// Where a trial must start: the configured start flange pose and how far from it the
/// robot's reported flange may be. A trial refuses to start from anywhere else, before
/// anything moves: a robot left elsewhere (jogged away, another program's pose) must
/// not start an insertion there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartPose {
    /// The flange pose (world).
    pub pose: Isometry3<f64>,
    /// The largest distance of the reported flange's origin from it, m.
    pub tolerance: f64,
    /// The largest rotation between the two, rad.
    pub angle_tolerance: f64,
}

/// A start refused: both poses as FANUC x, y, z (mm), w, p, r (deg), and how far apart.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error(
    "start pose: the robot reports its flange at {} mm/deg, {offset_mm:.2} mm and {angle_deg:.2}° from the configured task.start_pose_mm_deg {} (tolerance {tolerance_mm} mm, {tolerance_deg}°); move it there before running",
    mm_deg(reported),
    mm_deg(configured)
)]
pub struct StartPoseError {
    /// The reported flange pose.
    pub reported: [f32; 6],
    /// The configured one.
    pub configured: [f32; 6],
    /// The distance between their origins, mm.
    pub offset_mm: f64,
    /// The rotation between them, degrees.
    pub angle_deg: f64,
    /// The distance allowed, mm.
    pub tolerance_mm: f64,
    /// The rotation allowed, degrees.
    pub tolerance_deg: f64,
}

fn mm_deg(p: &[f32; 6]) -> String {
    format!(
        "[{:.2}, {:.2}, {:.2}, {:.2}, {:.2}, {:.2}]",
        p[0], p[1], p[2], p[3], p[4], p[5]
    )
}

impl StartPose {
    /// Whether `reported` (the robot's flange) is within the tolerances of the start.
    pub fn check(&self, reported: &Isometry3<f64>) -> Result<(), StartPoseError> {
        let offset = (reported.translation.vector - self.pose.translation.vector).norm();
        let angle = reported.rotation.angle_to(&self.pose.rotation);
        // NaN in the report fails the comparison, and so is refused.
        if offset <= self.tolerance && angle <= self.angle_tolerance {
            return Ok(());
        }
        let six = |p: &Isometry3<f64>| {
            let w = crate::stream_motion::wire::pose_to_wire(p);
            [w[0], w[1], w[2], w[3], w[4], w[5]]
        };
        Err(StartPoseError {
            reported: six(reported),
            configured: six(&self.pose),
            offset_mm: offset * 1e3,
            angle_deg: angle.to_degrees(),
            tolerance_mm: self.tolerance * 1e3,
            tolerance_deg: self.angle_tolerance.to_degrees(),
        })
    }
}

/// What the supervisor enforces.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorLimits {
    /// Largest tip force magnitude, N.
    pub max_force: f32,
    /// Largest tip torque magnitude, N·m.
    pub max_torque: f32,
    /// Oldest usable sensor sample, µs.
    pub max_sample_age_us: u64,
    /// The box the flange must stay in (world frame, m): lower corner.
    pub workspace_min: [f64; 3],
    /// Upper corner.
    pub workspace_max: [f64; 3],
}

impl SupervisorLimits {
    /// Limits for a 25 mm peg: 40 N and 3 N·m (40 N at the 60 mm peg's length is 2.4 N·m) (a Mini45 reads ±290 N and ±10 N·m;
    /// the paper's peaks were 5.7 N and 0.085 N·m), a sample at most 5 ms old (five
    /// sensor periods, under one 8 ms robot cycle), and a box of ±`reach` around `centre`.
    pub fn around(centre: &Isometry3<f64>, reach: f64) -> Self {
        let c = centre.translation.vector;
        Self {
            max_force: 40.0,
            max_torque: 3.0,
            max_sample_age_us: 5_000,
            workspace_min: [c.x - reach, c.y - reach, c.z - reach],
            workspace_max: [c.x + reach, c.y + reach, c.z + reach],
        }
    }
}

/// Why the supervisor stopped the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum StopReason {
    /// No sensor sample at all.
    SensorSilent,
    /// The sensor's newest poll failed.
    SensorPoll(PollError),
    /// The newest sample is older than allowed.
    SensorLate {
        /// The sample's age, µs.
        age_us: u64,
    },
    /// The sensor flagged an error in its status word.
    SensorStatus {
        /// The sample's status word (nonzero).
        status: u16,
    },
    /// A NaN or infinite wrench component.
    NonFiniteWrench,
    /// Tip force above the limit.
    Force {
        /// The tip force's magnitude, N.
        newtons: f32,
    },
    /// Tip torque above the limit.
    Torque {
        /// The tip torque's magnitude, N·m.
        newton_metres: f32,
    },
    /// The next setpoint would leave the workspace box (flange position, m).
    Workspace {
        /// The setpoint's flange position x, y, z, m.
        position: [f64; 3],
    },
    /// The admittance law could not produce a command.
    Law(LawError),
    /// The robot or the link to it failed.
    Robot(RobotFault),
    /// The robot did not execute the last command within its buffer's length.
    Unfinished,
    /// The controller could not be set up (a bad setting); nothing moved.
    Setup(SetupError),
    /// A stop was asked for from outside (SIGINT, SIGTERM: [`super::interrupt`]).
    Interrupted(super::interrupt::Interrupt),
}

impl StopReason {
    /// A short name of the kind of stop, for tables.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::SensorSilent => "sensor silent",
            Self::SensorPoll(_) => "sensor poll",
            Self::SensorLate { .. } => "sensor late",
            Self::SensorStatus { .. } => "sensor status",
            Self::NonFiniteWrench => "non-finite wrench",
            Self::Force { .. } => "force limit",
            Self::Torque { .. } => "torque limit",
            Self::Workspace { .. } => "workspace",
            Self::Law(_) => "law",
            Self::Robot(_) => "robot",
            Self::Unfinished => "unfinished",
            Self::Setup(_) => "setup",
            Self::Interrupted(_) => "interrupted",
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SensorSilent => write!(f, "sensor silent: no sample"),
            Self::SensorPoll(e) => write!(f, "sensor poll failed: {e}"),
            Self::SensorLate { age_us } => write!(f, "sensor sample late: {age_us} µs old"),
            Self::SensorStatus { status } => write!(f, "sensor status error 0x{status:04x}"),
            Self::NonFiniteWrench => write!(f, "non-finite wrench"),
            Self::Force { newtons } => write!(f, "force limit: {newtons:.1} N"),
            Self::Torque { newton_metres } => write!(f, "torque limit: {newton_metres:.3} N·m"),
            Self::Workspace { position: p } => write!(
                f,
                "setpoint outside the workspace: flange at ({:.1}, {:.1}, {:.1}) mm",
                p[0] * 1e3,
                p[1] * 1e3,
                p[2] * 1e3
            ),
            Self::Law(e) => write!(f, "admittance law: {e}"),
            Self::Robot(fault) => write!(f, "robot: {fault}"),
            Self::Unfinished => write!(f, "robot did not finish the last command"),
            Self::Setup(e) => write!(f, "setup: {e}"),
            Self::Interrupted(signal) => write!(f, "stopped by {signal}"),
        }
    }
}

impl std::error::Error for StopReason {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::SensorPoll(e) => Some(e),
            Self::Law(e) => Some(e),
            Self::Robot(e) => Some(e),
            Self::Setup(e) => Some(e),
            _ => None,
        }
    }
}

/// The checks, in the order the controller meets them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervisor {
    limits: SupervisorLimits,
}

impl Supervisor {
    /// A supervisor checking against `limits`.
    pub fn new(limits: SupervisorLimits) -> Self {
        Self { limits }
    }

    /// The limits it checks against.
    pub fn limits(&self) -> &SupervisorLimits {
        &self.limits
    }

    /// The sample's wrench if it may be used: present, fresh, clean status, finite.
    pub fn sample(
        &self,
        sample: &Result<SensorSample, SensorFault>,
    ) -> Result<Wrench<Sensor>, StopReason> {
        let s = match sample {
            Ok(s) => s,
            Err(SensorFault::Silent) => return Err(StopReason::SensorSilent),
            Err(SensorFault::Poll(e)) => return Err(StopReason::SensorPoll(*e)),
        };
        if s.status != 0 {
            return Err(StopReason::SensorStatus { status: s.status });
        }
        if s.age_us > self.limits.max_sample_age_us {
            return Err(StopReason::SensorLate { age_us: s.age_us });
        }
        let w = s.wrench;
        if !w.is_finite() {
            return Err(StopReason::NonFiniteWrench);
        }
        Ok(w)
    }

    /// The tip wrench against the force and torque limits (the same wrench the law sees).
    pub fn load(&self, force: &Vector3<f32>, torque: &Vector3<f32>) -> Result<(), StopReason> {
        let (f, m) = (force.norm(), torque.norm());
        if f > self.limits.max_force {
            return Err(StopReason::Force { newtons: f });
        }
        if m > self.limits.max_torque {
            return Err(StopReason::Torque { newton_metres: m });
        }
        Ok(())
    }

    /// The next flange setpoint against the workspace box.
    pub fn setpoint(&self, flange: &Isometry3<f64>) -> Result<(), StopReason> {
        let p = flange.translation.vector;
        let (lo, hi) = (&self.limits.workspace_min, &self.limits.workspace_max);
        let inside = (0..3).all(|i| p[i].is_finite() && p[i] >= lo[i] && p[i] <= hi[i]);
        if inside {
            Ok(())
        } else {
            Err(StopReason::Workspace {
                position: [p.x, p.y, p.z],
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_pose_refuses_a_flange_too_far_or_too_rotated_and_names_both() {
        use nalgebra::{Translation3, UnitQuaternion};
        let pose = Isometry3::from_parts(
            Translation3::new(0.55, 0.0, 0.4),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        let start = StartPose {
            pose,
            tolerance: 2e-3,
            angle_tolerance: 3f64.to_radians(),
        };
        let moved = |dx: f64, tilt_deg: f64| {
            Translation3::new(dx, 0.0, 0.0)
                * pose
                * UnitQuaternion::from_euler_angles(tilt_deg.to_radians(), 0.0, 0.0)
        };
        assert_eq!(start.check(&pose), Ok(()));
        assert_eq!(start.check(&moved(1.9e-3, 2.9)), Ok(()));
        let far = start.check(&moved(2.1e-3, 0.0)).unwrap_err();
        assert!((far.offset_mm - 2.1).abs() < 1e-9 && far.angle_deg.abs() < 1e-6);
        let text = far.to_string();
        assert!(
            text.contains("[552.10, 0.00, 400.00,") && text.contains("[550.00, 0.00, 400.00,"),
            "{text}"
        );
        let turned = start.check(&moved(0.0, 3.1)).unwrap_err();
        assert!((turned.angle_deg - 3.1).abs() < 1e-6, "{turned}");
        // A report with a NaN in it is not near anything.
        let mut broken = pose;
        broken.translation.vector.x = f64::NAN;
        assert!(start.check(&broken).is_err());
    }

    fn supervisor() -> Supervisor {
        Supervisor::new(SupervisorLimits::around(&Isometry3::identity(), 0.1))
    }

    fn sample(wrench: [f32; 6]) -> Result<SensorSample, SensorFault> {
        Ok(SensorSample {
            wrench: Wrench::from_array(wrench),
            age_us: 1_000,
            status: 0,
        })
    }

    #[test]
    fn a_clean_fresh_sample_passes_and_each_defect_is_named() {
        let s = supervisor();
        assert!(s.sample(&sample([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])).is_ok());
        assert_eq!(
            s.sample(&Err(SensorFault::Silent)),
            Err(StopReason::SensorSilent)
        );
        let mut late = sample([0.0; 6]);
        if let Ok(x) = late.as_mut() {
            x.age_us = 5_001;
        }
        assert_eq!(
            s.sample(&late),
            Err(StopReason::SensorLate { age_us: 5_001 })
        );
        let mut flagged = sample([0.0; 6]);
        if let Ok(x) = flagged.as_mut() {
            x.status = 0x8000;
        }
        assert_eq!(
            s.sample(&flagged),
            Err(StopReason::SensorStatus { status: 0x8000 })
        );
        assert_eq!(
            s.sample(&sample([0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0])),
            Err(StopReason::NonFiniteWrench)
        );
    }

    #[test]
    fn load_and_workspace_limits_are_inclusive_bounds() {
        let s = supervisor();
        let z = Vector3::zeros();
        assert!(s.load(&Vector3::new(0.0, 0.0, 40.0), &z).is_ok());
        assert!(matches!(
            s.load(&Vector3::new(30.0, 0.0, 30.0), &z),
            Err(StopReason::Force { .. })
        ));
        assert!(matches!(
            s.load(&z, &Vector3::new(0.0, 3.1, 0.0)),
            Err(StopReason::Torque { .. })
        ));
        let at = |x: f64| Isometry3::translation(x, 0.0, 0.0);
        assert!(s.setpoint(&at(0.1)).is_ok());
        assert!(matches!(
            s.setpoint(&at(0.1001)),
            Err(StopReason::Workspace { .. })
        ));
        assert!(s.setpoint(&at(f64::NAN)).is_err());
    }
}
