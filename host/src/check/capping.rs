//! Holding a learned model to the delay-aware check of a robot's loop: what `pegctl
//! model cap` writes and `pegctl demo` runs as "capped". A model as learned often asks
//! for more admittance than a sampled, delayed loop can take (docs/controller.md, "The
//! delay-aware check"); capping it keeps what it learned in shape (the
//! responsibilities, the yielding directions) and lowers only the gains the loop cannot
//! carry.

use shared::admittance::FeedLaw;
use shared::gmr::{CellGmr, CompileError, JointGaussian};

use crate::check::delay_check::{BlockVerdict, DelayError};
use crate::check::loop_settings::LoopSettings;
use crate::learn::joint::FitError;
use crate::learn::structure::{AdmittanceCap, cap_each};

/// Why a model could not be held to the check.
#[derive(Debug, thiserror::Error)]
pub enum CapError {
    /// The mixture is not of Theorem 1's structure, or a cap does not fit it.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The capped mixture does not compile for the cell.
    #[error(transparent)]
    Compile(#[from] CompileError),
    /// The loop's settings are not a loop the check can model.
    #[error(transparent)]
    Delay(#[from] DelayError),
}

/// A mixture held to the check, and what it took.
#[derive(Clone, Debug, PartialEq)]
pub struct Held {
    /// The capped mixture.
    pub mixture: Vec<JointGaussian>,
    /// Each component's caps at the end (the loop's cap, or lower where the check
    /// asked for it).
    pub caps: Vec<AdmittanceCap>,
    /// The loop's own cap, which every component started from.
    pub loop_cap: AdmittanceCap,
    /// Whether the check passes the capped mixture (it may not within the rounds).
    pub holds: bool,
}

impl Held {
    /// What was cut and why, a line per component whose cap the check lowered below
    /// the loop's (empty when none was).
    pub fn cuts(&self) -> Vec<String> {
        self.caps
            .iter()
            .enumerate()
            .filter(|(_, c)| c.linear < self.loop_cap.linear || c.angular < self.loop_cap.angular)
            .map(|(k, c)| {
                format!(
                    "component {k}: lateral cap {:.4} mm/s/N, tilt cap {:.3} °/s/N·m (the loop's {:.4}, {:.3}): the check's margin for it was short",
                    c.linear * 1e3,
                    c.angular.to_degrees(),
                    self.loop_cap.linear * 1e3,
                    self.loop_cap.angular.to_degrees()
                )
            })
            .collect()
    }
}

/// `mixture` within `cap`, each component's cap lowered until the delay check passes
/// the result on `feed` and `loop_settings`: capping a block's norm bounds its
/// eigenvalues, but a skew block's loop margin is smaller than its eigenvalues' moduli
/// say, and the GMR's slope between components can exceed every component's. Each
/// round lowers the cap of each failing component's axis by the shortfall the check
/// measured (98 % of it, so a figure landing on the cap in f32 clears it); a block the
/// check finds pushing (margin 0: an eigenvalue below zero, which no scaling repairs,
/// in practice f32 rounding of a block near zero) is zeroed in that component alone; a
/// failing blend or Jacobian lowers every component's cap. At most eight rounds.
pub fn hold_to_check(
    mixture: &[JointGaussian],
    cap: AdmittanceCap,
    feed: &FeedLaw,
    loop_settings: &LoopSettings,
) -> Result<Held, CapError> {
    let mut caps = vec![cap; mixture.len()];
    let mut held = cap_each(mixture, &caps)?;
    let mut holds = false;
    for _ in 0..8 {
        let (report, _) =
            crate::check::report::delay(&CellGmr::compile(&held)?, feed, loop_settings)?;
        if report.holds() {
            holds = true;
            break;
        }
        let g = report.margin.value();
        let lower = |cap: &mut f64, margin: f64| {
            if margin < g {
                *cap *= 0.98 * margin / g;
            }
        };
        // A component's own failing block: its cap lowered from the block's own size
        // (a skew block can fail well under the cap, which lowering the cap alone would
        // then not reach). The cap holds a block's Frobenius norm: from the verdict,
        // √(λ_max² + λ_min² + 2 skew²) of its symmetric and skew parts.
        let lower_block = |cap: &mut f64, b: &BlockVerdict| {
            if b.loop_margin < g {
                let size = (b.sym_max.powi(2) + b.sym_min.powi(2) + 2.0 * b.skew.powi(2)).sqrt();
                *cap = cap.min(size) * 0.98 * b.loop_margin / g;
            }
        };
        for (cap, c) in caps.iter_mut().zip(&report.components) {
            lower_block(&mut cap.linear, &c.lateral);
            lower_block(&mut cap.angular, &c.tilt);
        }
        let overall =
            |convex: f64, jacobian: Option<f64>| convex.min(jacobian.unwrap_or(f64::INFINITY));
        let lateral = overall(
            report.convex.lateral.margin,
            report.jacobian.map(|j| j.lateral.margin),
        );
        let tilt = overall(
            report.convex.tilt.margin,
            report.jacobian.map(|j| j.tilt.margin),
        );
        for cap in &mut caps {
            lower(&mut cap.linear, lateral);
            lower(&mut cap.angular, tilt);
        }
        held = cap_each(mixture, &caps)?;
    }
    if !holds {
        // The last round's caps, checked.
        holds = crate::check::report::delay(&CellGmr::compile(&held)?, feed, loop_settings)?
            .0
            .holds();
    }
    Ok(Held {
        mixture: held,
        caps,
        loop_cap: cap,
        holds,
    })
}
