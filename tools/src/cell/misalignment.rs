//! Where a trial starts: the peg's misalignment from the hole's axis, how a condition's
//! starts are drawn from its bounds, and Table I's conditions (the cell file's
//! `[misalignment]`, `cell_file`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::Rng;
use rand::rngs::StdRng;

/// How far the peg starts from the hole's axis, in the hole frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Misalignment {
    /// Lateral offset of the tip, m.
    pub offset: [f64; 2],
    /// Tilt about the hole's x and y axes, rad.
    pub tilt: [f64; 2],
}

/// How a condition's starts are drawn from its bounds (offset `r`, tilt `t`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MisalignmentDraw {
    /// The tip's x and y offsets each uniform on ±`r`, the tilts about the hole's x and y
    /// axes each uniform on ±`t` (so up to `r√2` radial and about `t√2` of tilt).
    PerAxis,
    /// The tip's offset uniform over the disc of radius `r` (`ρ = r√u₁`, `θ = 2πu₂`);
    /// the peg's axis uniform in direction over the cone of half-angle `t` (`cos α`
    /// uniform on `[cos t, 1]`, azimuth uniform), written as the tilts about x then y
    /// that point the axis there.
    Radial,
}

impl MisalignmentDraw {
    /// The name the cell file and `--misalignment` use.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PerAxis => "per-axis",
            Self::Radial => "radial",
        }
    }

    /// One condition's bounds as the table's header prints them.
    pub fn bounds_text(&self, offset_mm: f64, tilt_deg: f64) -> String {
        match self {
            Self::PerAxis => format!("±{offset_mm} mm, ±{tilt_deg}° per axis"),
            Self::Radial => format!("≤ {offset_mm} mm radial, ≤ {tilt_deg}° cone"),
        }
    }

    /// The share of starts whose radial offset is within `capture` for offset bound
    /// `offset` (both m), in closed form: the disc of radius `capture` within the square
    /// ±`offset` (per axis) or within the disc of radius `offset` (radial).
    pub fn share_within(&self, offset: f64, capture: f64) -> f64 {
        if offset <= 0.0 || capture >= offset * std::f64::consts::SQRT_2 {
            return 1.0;
        }
        match self {
            Self::Radial => (capture / offset).min(1.0).powi(2),
            Self::PerAxis => {
                let (r, c) = (offset, capture);
                let disc = std::f64::consts::PI * c * c;
                let outside = if c > r {
                    // Four circular segments beyond the square's sides.
                    4.0 * (c * c * (r / c).acos() - r * (c * c - r * r).sqrt())
                } else {
                    0.0
                };
                (disc - outside) / (4.0 * r * r)
            }
        }
    }
}

impl Misalignment {
    /// Drawn uniformly within ±`offset` m and ±`tilt` rad on each axis.
    pub fn draw(offset: f64, tilt: f64, rng: &mut StdRng) -> Self {
        Self::draw_with(MisalignmentDraw::PerAxis, offset, tilt, rng)
    }

    /// Drawn by `draw` within `offset` m and `tilt` rad.
    pub fn draw_with(draw: MisalignmentDraw, offset: f64, tilt: f64, rng: &mut StdRng) -> Self {
        match draw {
            MisalignmentDraw::PerAxis => {
                let mut u = |a: f64| {
                    if a > 0.0 {
                        rng.random_range(-a..=a)
                    } else {
                        0.0
                    }
                };
                Self {
                    offset: [u(offset), u(offset)],
                    tilt: [u(tilt), u(tilt)],
                }
            }
            MisalignmentDraw::Radial => {
                let tau = std::f64::consts::TAU;
                let rho = offset.max(0.0) * rng.random::<f64>().sqrt();
                let theta = tau * rng.random::<f64>();
                let cos_alpha = 1.0 - rng.random::<f64>() * (1.0 - tilt.max(0.0).cos());
                let alpha = cos_alpha.clamp(-1.0, 1.0).acos();
                let phi = tau * rng.random::<f64>();
                // The axis (sin α cos φ, sin α sin φ, cos α) as R_y(p) R_x(r) e_z =
                // (sin p cos r, −sin r, cos p cos r).
                let axis = [
                    alpha.sin() * phi.cos(),
                    alpha.sin() * phi.sin(),
                    alpha.cos(),
                ];
                Self {
                    offset: [rho * theta.cos(), rho * theta.sin()],
                    tilt: [(-axis[1]).asin(), axis[0].atan2(axis[2])],
                }
            }
        }
    }

    /// The angle between the peg's axis and the hole's, rad.
    pub fn tilt_angle(&self) -> f64 {
        (self.tilt[0].cos() * self.tilt[1].cos())
            .clamp(-1.0, 1.0)
            .acos()
    }

    /// The radial offset, m.
    pub fn radial(&self) -> f64 {
        self.offset[0].hypot(self.offset[1])
    }

    /// The peg tip's start pose in the hole frame, `approach` m above the top face.
    pub fn tip_in_hole(&self, approach: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.offset[0], self.offset[1], approach),
            UnitQuaternion::from_euler_angles(self.tilt[0], self.tilt[1], 0.0),
        )
    }
}

/// One of Table I's conditions: the bounds of the start misalignment (drawn per axis or
/// radially, [`MisalignmentDraw`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Condition {
    pub name: &'static str,
    pub offset_mm: f64,
    pub tilt_deg: f64,
    /// The paper's row: success %, cycle s, contact force N, contact torque N·m (none
    /// for a condition beyond the paper).
    pub paper: Option<(f64, f64, f64, f64)>,
}

/// Table I's conditions and the paper's results for them, and beyond the paper (e):
/// ±3 mm and ±5°, outside the chamfers' capture range (2.02 mm), where a start can
/// land on the top face and only a search brings it to the hole.
pub const CONDITIONS: [Condition; 5] = [
    Condition {
        name: "(a)",
        offset_mm: 1.0,
        tilt_deg: 1.0,
        paper: Some((100.0, 2.2, 1.87, 0.023)),
    },
    Condition {
        name: "(b)",
        offset_mm: 2.0,
        tilt_deg: 1.0,
        paper: Some((100.0, 2.3, 2.03, 0.025)),
    },
    Condition {
        name: "(c)",
        offset_mm: 1.0,
        tilt_deg: 3.0,
        paper: Some((96.0, 2.8, 1.91, 0.032)),
    },
    Condition {
        name: "(d)",
        offset_mm: 2.0,
        tilt_deg: 3.0,
        paper: Some((96.0, 2.8, 2.21, 0.030)),
    },
    Condition {
        name: "(e)",
        offset_mm: 3.0,
        tilt_deg: 5.0,
        paper: None,
    },
];
