//! How well a model predicts demonstrations it was not fitted to: the paper's
//! "average estimation error" (0.213 mm/s, standard deviation 2.2 mm/s), for the lateral
//! velocity `v_x, v_y`, through the shared f32 evaluator the controller runs.

use shared::frames::{Tip, Wrench};
use shared::gmr::CellGmr;

use super::joint::JointSample;

/// Prediction errors (predicted − demonstrated) of `v_x`, `v_y`, mm/s.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Errors {
    /// Every error, both axes pooled.
    pub values: Vec<f64>,
}

impl Errors {
    /// Adds one demonstration's samples (`[w_tip; ẋ_tip]`, SI); samples the evaluator
    /// refuses (non-finite) are skipped.
    pub fn add(&mut self, gmr: &CellGmr, samples: &[JointSample]) {
        for s in samples {
            let w = Wrench::<Tip>::from_array(std::array::from_fn(|i| s[i] as f32));
            if let Ok(v) = gmr.evaluate(&w) {
                self.values.push((f64::from(v[0]) - s[6]) * 1e3);
                self.values.push((f64::from(v[1]) - s[7]) * 1e3);
            }
        }
    }

    /// Mean error, mm/s.
    pub fn mean(&self) -> f64 {
        self.values.iter().sum::<f64>() / self.values.len().max(1) as f64
    }

    /// Standard deviation of the error, mm/s.
    pub fn std(&self) -> f64 {
        let m = self.mean();
        (self.values.iter().map(|e| (e - m).powi(2)).sum::<f64>() / self.values.len().max(1) as f64)
            .sqrt()
    }

    /// Root-mean-square error, mm/s.
    pub fn rms(&self) -> f64 {
        (self.values.iter().map(|e| e * e).sum::<f64>() / self.values.len().max(1) as f64).sqrt()
    }

    /// Mean absolute error, mm/s.
    pub fn mean_abs(&self) -> f64 {
        self.values.iter().map(|e| e.abs()).sum::<f64>() / self.values.len().max(1) as f64
    }

    /// One line for a report, with the paper's figure beside.
    pub fn summary(&self) -> String {
        format!(
            "mean {:.3} mm/s, std {:.3} mm/s, mean |error| {:.3} mm/s over {} values (the paper: 0.213 ± 2.2 mm/s)",
            self.mean(),
            self.std(),
            self.mean_abs(),
            self.values.len()
        )
    }
}

/// A Fig. 10-style PNG: demonstrated and predicted `v_x`, `v_y` (mm/s) against time in
/// the contact phase of one demonstration.
pub fn fig10(gmr: &CellGmr, samples: &[JointSample], path: &std::path::Path) -> Result<(), String> {
    use crate::plot::{Series, panels};
    let t = |i: usize| i as f64 * 1e-3;
    let predicted: Vec<[f64; 2]> = samples
        .iter()
        .map(|s| {
            let w = Wrench::<Tip>::from_array(std::array::from_fn(|i| s[i] as f32));
            gmr.evaluate(&w).map_or([f64::NAN; 2], |v| {
                [f64::from(v[0]) * 1e3, f64::from(v[1]) * 1e3]
            })
        })
        .collect();
    let axis = |k: usize, name: &'static str| {
        (
            name,
            vec![
                Series {
                    name: "demonstrated",
                    points: samples
                        .iter()
                        .enumerate()
                        .map(|(i, s)| (t(i), s[6 + k] * 1e3))
                        .collect(),
                },
                Series {
                    name: "GMR",
                    points: predicted
                        .iter()
                        .enumerate()
                        .map(|(i, p)| (t(i), p[k]))
                        .collect(),
                },
            ],
        )
    };
    panels(
        path,
        "Demonstrated and GMR-predicted corrective velocity (held out)",
        "time in contact (s)",
        &[axis(0, "v_x (mm/s)"), axis(1, "v_y (mm/s)")],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, Vector6};
    use shared::gmr::JointGaussian;

    #[test]
    fn errors_are_the_difference_from_the_damper() {
        // One damper v_x = 2e-3 F_x: samples whose velocity is off by exactly +1 mm/s
        // on v_x and −1 mm/s on v_y give errors −1 and +1: mean 0, std 1, |e| 1, RMS 1.
        let mut a = SMatrix::<f64, 4, 6>::zeros();
        a[(0, 0)] = 2e-3;
        let gmr = CellGmr::compile(&[JointGaussian::constant_admittance(&a)]).unwrap();
        let samples: Vec<JointSample> = (0..10)
            .map(|i| {
                let f = i as f64 * 0.1;
                let v = a * Vector6::new(f, 0.0, 0.0, 0.0, 0.0, 0.0);
                [
                    f,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    v[0] + 1e-3,
                    v[1] - 1e-3,
                    0.0,
                    0.0,
                ]
            })
            .collect();
        let mut e = Errors::default();
        e.add(&gmr, &samples);
        assert_eq!(e.values.len(), 20);
        assert!(
            e.mean().abs() < 1e-4
                && (e.std() - 1.0).abs() < 1e-3
                && (e.mean_abs() - 1.0).abs() < 1e-3
                && (e.rms() - 1.0).abs() < 1e-3,
            "{}",
            e.summary()
        );
    }
}
