//! Small rotations as the integrator meets them every substep (a peg turning at
//! 1 rad/s turns 50 µrad in one): their quaternions and rotation vectors by series
//! exact to rounding, without the sines, cosines and arctangents nalgebra's general
//! forms take (a tenth of a substep's time). Larger rotations take nalgebra's.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Rotations up to this angle (rad) take the series.
const SMALL: f64 = 1e-2;

/// The rotation by the rotation vector `v` (axis × angle), as
/// `UnitQuaternion::from_scaled_axis`.
pub fn turn(v: Vector3<f64>) -> UnitQuaternion<f64> {
    let theta2 = v.norm_squared();
    if theta2 > SMALL * SMALL {
        return UnitQuaternion::from_scaled_axis(v);
    }
    // cos(θ/2) and sin(θ/2)/θ; the first terms left out are (θ/2)⁸/8! and (θ/2)⁶/7!.
    let h2 = theta2 / 4.0;
    let cos = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0));
    let sin_over = 0.5 * (1.0 - h2 / 6.0 * (1.0 - h2 / 20.0));
    UnitQuaternion::new_unchecked(Quaternion::new(
        cos,
        v.x * sin_over,
        v.y * sin_over,
        v.z * sin_over,
    ))
}

/// The rotation vector (axis × angle, angle ≤ π) of `q`, as
/// `UnitQuaternion::scaled_axis`.
pub fn rotation_vector(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = (q.scalar(), q.vector());
    let n2 = v.norm_squared();
    if w <= 0.0 || n2 > (0.5 * SMALL) * (0.5 * SMALL) {
        return q.scaled_axis();
    }
    // 2·atan(x)/x·(1/w) times v, x = |v|/w; the first term left out is x⁸/9.
    let x2 = n2 / (w * w);
    let series = 1.0 - x2 * (1.0 / 3.0 - x2 * (1.0 / 5.0 - x2 / 7.0));
    v * (2.0 * series / w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against nalgebra's general forms, over angles from nothing to past the
    /// series' range, in every direction.
    #[test]
    fn small_rotations_match_nalgebras_to_rounding() {
        for k in 0..400 {
            let angle = 1e-9 * 1.05f64.powi(k); // 1e-9 … 3e-1 rad
            let dir = Vector3::new((k as f64).sin(), (k as f64 * 0.7).cos(), 0.3).normalize();
            let v = dir * angle;
            let (ours, theirs) = (turn(v), UnitQuaternion::from_scaled_axis(v));
            assert!(
                (ours.coords - theirs.coords).norm() < 4e-16,
                "{angle}: {ours} {theirs}"
            );
            let back = rotation_vector(&theirs);
            assert!(
                (back - v).norm() < 4e-16 * angle.max(1e-3),
                "{angle}: {back} {v}"
            );
            // The other sign of the same rotation.
            let flipped = UnitQuaternion::new_unchecked(-theirs.into_inner());
            assert!((rotation_vector(&flipped) - v).norm() < 1e-12 * angle.max(1.0));
        }
    }
}
