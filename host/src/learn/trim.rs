//! Trimming a demonstration to its contact phase.
//!
//! The admittance is learned from contact only: before the peg touches the chamfer
//! the wrench is sensor noise and the velocity is the person's free approach, which
//! would teach the model to move at zero wrench (a preload, against Theorem 1's
//! condition 14). The rule, applied to the smoothed tip wrench:
//!
//! - a sample is *in contact* when the force magnitude `|F|` is at least
//!   `threshold` (default 0.5 N, well above the Mini45's noise of a few 0.01 N and
//!   below the paper's contact forces of 2–6 N);
//! - contact *starts* at the first sample of the first run of at least `hold`
//!   consecutive in-contact samples (default 20, i.e. 20 ms at 1 kHz, so a tap or a
//!   spike does not start it) and *ends* after the last sample of the last such run;
//! - everything between is kept, including brief losses of contact inside.

/// The contact rule's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactRule {
    /// Force magnitude at which a sample counts as in contact, N.
    pub threshold: f64,
    /// Consecutive in-contact samples that make a contact.
    pub hold: usize,
}

impl Default for ContactRule {
    fn default() -> Self {
        Self {
            threshold: 0.5,
            hold: 20,
        }
    }
}

/// Why a demonstration has no contact phase.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TrimError {
    /// No run of `hold` in-contact samples.
    #[error("no contact: |F| never stays at or above {threshold} N for {hold} samples")]
    NoContact {
        /// The threshold, N.
        threshold: f64,
        /// The run length, samples.
        hold: usize,
    },
    /// A wrench is NaN or infinite.
    #[error("wrench {index} is not finite")]
    NonFinite {
        /// The offending sample.
        index: usize,
    },
}

/// The index range of the contact phase of tip wrenches `[F_x F_y F_z M_x M_y M_z]`.
pub fn contact_phase(
    wrenches: &[[f64; 6]],
    rule: &ContactRule,
) -> Result<std::ops::Range<usize>, TrimError> {
    if let Some(index) = wrenches
        .iter()
        .position(|w| !w.iter().all(|x| x.is_finite()))
    {
        return Err(TrimError::NonFinite { index });
    }
    let hold = rule.hold.max(1);
    let mut runs = Vec::new(); // (start, end) of runs of at least `hold` samples
    let mut run_start = None;
    for (i, w) in wrenches.iter().enumerate() {
        let touching = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt() >= rule.threshold;
        match (touching, run_start) {
            (true, None) => run_start = Some(i),
            (false, Some(s)) => {
                if i - s >= hold {
                    runs.push((s, i));
                }
                run_start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = run_start.filter(|s| wrenches.len() - s >= hold) {
        runs.push((s, wrenches.len()));
    }
    match (runs.first(), runs.last()) {
        (Some(first), Some(last)) => Ok(first.0..last.1),
        _ => Err(TrimError::NoContact {
            threshold: rule.threshold,
            hold,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn force(fz: &[f64]) -> Vec<[f64; 6]> {
        fz.iter().map(|&f| [0.0, 0.0, f, 0.0, 0.0, 0.0]).collect()
    }

    #[test]
    fn keeps_from_first_to_last_sustained_contact() {
        // spike (ignored) · contact · brief loss (kept) · contact · release
        let mut fz = vec![0.0; 10];
        fz[3] = 5.0;
        fz.extend(vec![2.0; 5]); // 10..15
        fz.extend(vec![0.1; 2]); // 15..17
        fz.extend(vec![3.0; 4]); // 17..21
        fz.extend(vec![0.0; 6]);
        let rule = ContactRule {
            threshold: 0.5,
            hold: 3,
        };
        assert_eq!(contact_phase(&force(&fz), &rule), Ok(10..21));
    }

    #[test]
    fn contact_to_the_end_and_lateral_force_count() {
        let w: Vec<[f64; 6]> = (0..10)
            .map(|i| {
                if i >= 4 {
                    [0.4, 0.4, 0.0, 0.0, 0.0, 0.0]
                } else {
                    [0.0; 6]
                }
            })
            .collect();
        let rule = ContactRule {
            threshold: 0.5,
            hold: 2,
        };
        assert_eq!(contact_phase(&w, &rule), Ok(4..10));
    }

    #[test]
    fn no_contact_is_an_error() {
        let rule = ContactRule::default();
        assert!(matches!(
            contact_phase(&force(&[0.1; 100]), &rule),
            Err(TrimError::NoContact { .. })
        ));
        assert_eq!(
            contact_phase(&force(&[0.1, f64::NAN]), &rule),
            Err(TrimError::NonFinite { index: 1 })
        );
    }
}
