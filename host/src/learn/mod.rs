//! Learning the state-varying admittance from demonstrations (paper §II-B, §III;
//! issue 7). Each processing step is a plain function over samples, in the order the
//! chain applies them (docs/learning.md):
//!
//! 1. the motion-capture clock mapped onto the sensor clock (offset and drift,
//!    least squares over paired timestamps): [`align::ClockMap`];
//! 2. the corrective velocity of the peg tip from marker-body poses
//!    ([`kinematics::tip_twists`]) and the wrench moved to the tip with the shared
//!    [`shared::frames::Transform`] ([`kinematics::wrenches_at_tip`]);
//! 3. both streams on one time base, by linear interpolation ([`align::resample`]);
//! 4. smoothing ([`align::moving_average`]);
//! 5. only the contact phase kept ([`trim::contact_phase`]);
//! 6. demonstrations of different speeds aligned to a reference ([`dtw`]);
//! 7. K-means++ and EM for the 10-D joint mixture, BIC for K ([`gmm`], [`kmeans`]).
//!
//! [`csv`] reads and writes the sample tables the commands in [`cli`] use.

pub mod align;
pub mod cli;
pub mod csv;
pub mod dtw;
pub mod gmm;
pub mod kinematics;
pub mod kmeans;
pub mod trim;

/// Names of the joint channels, in the order of `shared::gmr::JointGaussian`.
pub const JOINT_CHANNELS: [&str; shared::gmr::JOINT_DIM] =
    ["Fx", "Fy", "Fz", "Mx", "My", "Mz", "vx", "vy", "wx", "wy"];
/// Names of the wrench channels (the GMR's input).
pub const WRENCH_CHANNELS: [&str; shared::gmr::WRENCH_DIM] = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"];
/// Names of the velocity channels (the GMR's output).
pub const VELOCITY_CHANNELS: [&str; shared::gmr::VELOCITY_DIM] = ["vx", "vy", "wx", "wy"];
