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
pub mod pipeline;
pub mod structure;
pub mod trim;

/// Names of the joint channels, in the order of `shared::gmr::JointGaussian`.
pub const JOINT_CHANNELS: [&str; shared::gmr::JOINT_DIM] =
    ["Fx", "Fy", "Fz", "Mx", "My", "Mz", "vx", "vy", "wx", "wy"];
/// Names of the wrench channels (the GMR's input).
pub const WRENCH_CHANNELS: [&str; shared::gmr::WRENCH_DIM] = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"];
/// Names of the velocity channels (the GMR's output).
pub const VELOCITY_CHANNELS: [&str; shared::gmr::VELOCITY_DIM] = ["vx", "vy", "wx", "wy"];

use gmm::{D, Sample};

/// Demonstrations aligned by DTW, ready to stack into the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct Aligned {
    /// Index of the reference demonstration (the one of median length).
    pub reference: usize,
    /// Every demonstration warped onto the reference's time base, concatenated:
    /// `demos × reference length` samples, in SI units.
    pub samples: Vec<Sample>,
    /// Each demonstration's DTW cost against the reference (standardised units).
    pub costs: Vec<f64>,
}

/// Aligns processed demonstrations (tip wrench and velocity, contact phase only) to
/// the one of median length with banded DTW on all ten channels, standardised over
/// all demonstrations, and warps each onto the reference's time base
/// ([`dtw::warp_onto`]). `band_fraction` of the longer sequence is the Sakoe–Chiba
/// half-width (0.1 for 10 %).
pub fn align_demonstrations(
    demos: &[Vec<Sample>],
    band_fraction: f64,
) -> Result<Aligned, dtw::DtwError> {
    let mut by_length: Vec<usize> = (0..demos.len()).collect();
    by_length.sort_by_key(|&i| demos[i].len());
    let Some(&reference) = by_length.get(demos.len() / 2) else {
        return Err(dtw::DtwError::Empty);
    };
    let flat: Vec<Vec<f64>> = demos.iter().map(|d| d.concat()).collect();
    let views: Vec<&[f64]> = flat.iter().map(Vec::as_slice).collect();
    let standard = dtw::standardise(&views, D)?;
    let ref_len = demos[reference].len();
    let mut samples = Vec::with_capacity(demos.len() * ref_len);
    let mut costs = Vec::with_capacity(demos.len());
    for (demo, z) in flat.iter().zip(&standard) {
        let longer = ref_len.max(z.len() / D);
        let band = (band_fraction.max(0.0) * longer as f64).ceil() as usize;
        let alignment = dtw::dtw(&standard[reference], z, D, Some(band))?;
        let warped = dtw::warp_onto(&alignment.path, demo, D, ref_len);
        samples.extend(
            warped
                .chunks_exact(D)
                .map(|r| core::array::from_fn(|c| r[c])),
        );
        costs.push(alignment.cost);
    }
    Ok(Aligned {
        reference,
        samples,
        costs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demonstrations_at_different_speeds_align_onto_the_reference() {
        // One demonstration and copies played at half and double speed.
        let base: Vec<Sample> = (0..40)
            .map(|i| {
                let t = i as f64 / 40.0;
                core::array::from_fn(|c| (t * (c + 1) as f64 * 3.0).sin() + c as f64)
            })
            .collect();
        let slow: Vec<Sample> = base.iter().flat_map(|s| [*s, *s]).collect();
        let fast: Vec<Sample> = base.iter().step_by(2).copied().collect();
        let aligned = align_demonstrations(&[slow, base.clone(), fast], 0.1).unwrap();
        assert_eq!(aligned.reference, 1);
        assert_eq!(aligned.samples.len(), 3 * 40);
        // The slowed copy warps back exactly; the reference onto itself too.
        assert_eq!(&aligned.samples[..40], &base[..]);
        assert_eq!(&aligned.samples[40..80], &base[..]);
        assert_eq!(aligned.costs[..2], [0.0, 0.0]);
        assert!(align_demonstrations(&[], 0.1).is_err());
    }
}
