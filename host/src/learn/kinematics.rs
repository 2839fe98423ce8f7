//! The two quantities the mixture is fitted over, at the peg tip (paper §II-B):
//! the contact wrench moved from the sensor origin to the tip (eq. 1), and the
//! corrective velocity `[v_x, v_y, ω_x, ω_y]` of the tip, from the motion-capture
//! poses of the marker body.
//!
//! Both moves between frames go through the shared [`Transform`], the same code the
//! controller runs; only the differentiation of poses is done here.

use nalgebra::{Rotation3, Vector3};
use shared::frames::{Frame, Sensor, Tip, Transform, Twist, Wrench};

use super::align::{AlignError, moving_average};

/// The rigid body the motion-capture markers define on the HDD.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MarkerBody;
impl Frame for MarkerBody {
    const NAME: &'static str = "marker body";
}

/// A tracked pose of the marker body in the motion-capture frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Columns are the marker body's axes in the motion-capture frame.
    pub rotation: Rotation3<f64>,
    /// The marker body's origin in the motion-capture frame, m.
    pub position: Vector3<f64>,
}

/// How velocities are estimated from poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityOptions {
    /// Central differences span ±`half_span` samples: a wider span averages out
    /// tracking noise (a difference over `2h` samples is the mean of `2h` one-sample
    /// differences) at the cost of bandwidth. Near the ends the span is one-sided.
    pub half_span: usize,
    /// Moving-average window applied to the differences, samples (1: none).
    pub smoothing: usize,
}

impl Default for VelocityOptions {
    /// ±5 samples (≈ ±5 ms at 960 Hz) and a 9-sample average.
    fn default() -> Self {
        Self {
            half_span: 5,
            smoothing: 9,
        }
    }
}

/// Why velocities or tip wrenches cannot be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// Fewer than two poses, or times and poses of different lengths.
    #[error("{poses} poses with {times} times: need two or more, one time each")]
    TooFewPoses {
        /// Poses given.
        poses: usize,
        /// Times given.
        times: usize,
    },
    /// The central-difference half span is zero.
    #[error("the difference half span must be at least one sample")]
    ZeroSpan,
    /// Times, poses or wrenches that are not finite, or times that do not increase.
    #[error(transparent)]
    Samples(#[from] AlignError),
}

/// The corrective velocity `[v_x, v_y, ω_x, ω_y]` of the peg tip in the tip frame, one
/// per pose. `marker_to_tip` is the pose of the tip in the marker body (from the HDD's
/// configuration, e.g. a calibration of the tip against the markers).
///
/// The marker body's twist is estimated by central differences (linear velocity of
/// its origin from positions, angular velocity from the relative rotation
/// `R(t+h) R(t−h)ᵀ`), expressed in the body's own axes, moved to the tip with the
/// shared [`Transform::twist`], and smoothed.
pub fn tip_twists(
    times: &[f64],
    poses: &[Pose],
    marker_to_tip: &Transform<MarkerBody, Tip>,
    options: &VelocityOptions,
) -> Result<Vec<[f64; 4]>, KinematicsError> {
    if poses.len() < 2 || times.len() != poses.len() {
        return Err(KinematicsError::TooFewPoses {
            poses: poses.len(),
            times: times.len(),
        });
    }
    if options.half_span == 0 {
        return Err(KinematicsError::ZeroSpan);
    }
    let finite = |p: &Pose| {
        p.position.iter().all(|x| x.is_finite())
            && p.rotation.matrix().iter().all(|x| x.is_finite())
    };
    if let Some(index) = poses.iter().position(|p| !finite(p)) {
        return Err(AlignError::NonFinite { index }.into());
    }
    if let Some(index) = times.iter().position(|t| !t.is_finite()) {
        return Err(AlignError::NonFinite { index }.into());
    }
    if let Some(index) = (1..times.len()).find(|&i| times[i] <= times[i - 1]) {
        return Err(AlignError::NotIncreasing { index }.into());
    }
    let n = poses.len();
    let raw: Vec<[f64; 4]> = (0..n)
        .map(|i| {
            let lo = i.saturating_sub(options.half_span);
            let hi = (i + options.half_span).min(n - 1);
            let dt = times[hi] - times[lo];
            let v_world = (poses[hi].position - poses[lo].position) / dt;
            let turn = poses[hi].rotation * poses[lo].rotation.inverse();
            // Through a quaternion: `Rotation3::scaled_axis` takes acos of the trace,
            // which rounding pushes past 1 for a body at rest (NaN).
            let w_world = nalgebra::UnitQuaternion::from_rotation_matrix(&turn).scaled_axis() / dt;
            // The body twist: velocity of the body origin and angular velocity, in body axes.
            let to_body = poses[i].rotation.inverse();
            let body: Twist<MarkerBody> = Twist::new(
                (to_body * v_world).cast::<f32>(),
                (to_body * w_world).cast::<f32>(),
            );
            let tip = marker_to_tip.twist(&body);
            [tip.linear.x, tip.linear.y, tip.angular.x, tip.angular.y].map(f64::from)
        })
        .collect();
    Ok(moving_average(&raw, options.smoothing.max(1))?)
}

/// The wrenches moved from the sensor origin to the peg tip with the shared
/// transform (eq. 1 when the tip is on the sensor's axis).
pub fn wrenches_at_tip(
    wrenches: &[[f64; 6]],
    sensor_to_tip: &Transform<Sensor, Tip>,
) -> Result<Vec<[f64; 6]>, KinematicsError> {
    if let Some(index) = wrenches
        .iter()
        .position(|w| !w.iter().all(|x| x.is_finite()))
    {
        return Err(AlignError::NonFinite { index }.into());
    }
    Ok(wrenches
        .iter()
        .map(|w| {
            let at_sensor: Wrench<Sensor> = Wrench::from_array(w.map(|x| x as f32));
            sensor_to_tip.wrench(&at_sensor).to_array().map(f64::from)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_body_at_rest_has_zero_velocity_not_nan() {
        // Identical rotation matrices: their product's trace rounds past 3, which
        // `Rotation3::angle` turns into NaN; the quaternion path does not.
        let rotation = Rotation3::from_euler_angles(0.1, 0.0, 0.3);
        let poses = vec![
            Pose {
                rotation,
                position: Vector3::new(0.01, 0.0, 0.15)
            };
            50
        ];
        let times: Vec<f64> = (0..50).map(|i| i as f64 / 960.0).collect();
        let tip =
            Transform::<MarkerBody, Tip>::new(Rotation3::identity(), Vector3::new(0.0, 0.0, -0.15));
        let v = tip_twists(&times, &poses, &tip, &VelocityOptions::default()).expect("finite");
        assert!(v.iter().flatten().all(|x| *x == 0.0), "{:?}", &v[..2]);
    }

    #[test]
    fn tip_velocity_of_a_screw_motion_matches_the_analytic_one() {
        // The body translates at v and turns at ω (world frame) from an arbitrary pose;
        // the tip sits at r in the body, with its own axes turned about z.
        let v = Vector3::new(0.01, -0.02, 0.005);
        let w = Vector3::new(0.3, -0.2, 0.1);
        let r0 = Rotation3::from_euler_angles(0.2, -0.4, 1.0);
        let tip_in_body = Vector3::new(0.01, 0.02, -0.12);
        let tip_axes = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let marker_to_tip =
            Transform::<MarkerBody, Tip>::new(tip_axes.cast::<f32>(), tip_in_body.cast::<f32>());
        let times: Vec<f64> = (0..200).map(|i| i as f64 / 960.0).collect();
        let poses: Vec<Pose> = times
            .iter()
            .map(|&t| Pose {
                rotation: Rotation3::new(w * t) * r0,
                position: Vector3::new(0.4, 0.1, 0.2) + v * t,
            })
            .collect();
        let options = VelocityOptions {
            half_span: 3,
            smoothing: 1,
        };
        let got = tip_twists(&times, &poses, &marker_to_tip, &options).unwrap();
        for (i, t) in times.iter().enumerate() {
            // Independent: the tip point's world velocity v + ω × (R r), then tip axes.
            let r = poses[i].rotation;
            let tip_axes_world = r * tip_axes;
            let v_tip = tip_axes_world.inverse() * (v + w.cross(&(r * tip_in_body)));
            let w_tip = tip_axes_world.inverse() * w;
            let expected = [v_tip.x, v_tip.y, w_tip.x, w_tip.y];
            for (g, e) in got[i].iter().zip(&expected) {
                assert!(
                    (g - e).abs() < 2e-6,
                    "t = {t}: {:?} vs {expected:?}",
                    got[i]
                );
            }
        }
    }

    #[test]
    fn smoothing_reduces_tracking_noise() {
        use rand::rngs::StdRng;
        use rand::{Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(9);
        let times: Vec<f64> = (0..2000).map(|i| i as f64 / 960.0).collect();
        let poses: Vec<Pose> = times
            .iter()
            .map(|_| Pose {
                rotation: Rotation3::identity(),
                position: Vector3::new(rng.random_range(-1e-5..1e-5), 0.0, 0.0),
            })
            .collect();
        let identity = Transform::<MarkerBody, Tip>::along_z(0.0);
        let rms = |o: &VelocityOptions| {
            let v = tip_twists(&times, &poses, &identity, o).unwrap();
            (v.iter().map(|x| x[0] * x[0]).sum::<f64>() / v.len() as f64).sqrt()
        };
        let raw = rms(&VelocityOptions {
            half_span: 1,
            smoothing: 1,
        });
        let filtered = rms(&VelocityOptions::default());
        assert!(filtered < raw / 5.0, "{filtered} vs {raw}");
    }

    #[test]
    fn tip_wrench_is_eq_1() {
        let length: f64 = 0.085;
        let w = [1.5, -2.0, 7.0, 0.03, -0.02, 0.01];
        let got = wrenches_at_tip(&[w], &Transform::along_z(-length as f32)).unwrap()[0];
        // Eq. (1) written out: M_x − L F_y, M_y + L F_x.
        let expected = [
            w[0],
            w[1],
            w[2],
            w[3] - length * w[1],
            w[4] + length * w[0],
            w[5],
        ];
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).abs() < 1e-6, "{got:?} vs {expected:?}");
        }
    }

    #[test]
    fn bad_poses_are_errors() {
        let id = Transform::<MarkerBody, Tip>::along_z(0.0);
        let p = Pose {
            rotation: Rotation3::identity(),
            position: Vector3::zeros(),
        };
        let o = VelocityOptions::default();
        assert!(matches!(
            tip_twists(&[0.0], &[p], &id, &o),
            Err(KinematicsError::TooFewPoses { .. })
        ));
        assert_eq!(
            tip_twists(&[0.0, 0.0], &[p, p], &id, &o),
            Err(KinematicsError::Samples(AlignError::NotIncreasing {
                index: 1
            }))
        );
        let nan = Pose {
            position: Vector3::new(f64::NAN, 0.0, 0.0),
            ..p
        };
        assert_eq!(
            tip_twists(&[0.0, 1.0], &[p, nan], &id, &o),
            Err(KinematicsError::Samples(AlignError::NonFinite { index: 1 }))
        );
    }
}
