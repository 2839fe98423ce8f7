//! Human-readable reports: a model's stability (Theorem 1) and its physical reading
//! (the dampers `A^i`, their preloads, and what the law commands for probe wrenches).

use std::fmt::Write as _;

use nalgebra::Vector3;
use shared::admittance::{AdmittanceLaw, FeedLaw, TwistLimits};
use shared::frames::{Tip, Wrench};
use shared::gmr::CellGmr;
use shared::stability::{self, Condition, StabilityReport};

pub use crate::check::loop_settings::StabilitySettings;

fn verdict(c: &Condition) -> &'static str {
    if c.holds { "holds" } else { "FAILS" }
}

/// Checks and formats Theorem 1 for a compiled model.
pub fn stability(
    gmr: &CellGmr,
    feed: &FeedLaw,
    settings: &StabilitySettings,
) -> (StabilityReport<{ shared::gmr::CELL_CAPACITY }>, String) {
    let report = stability::check(gmr, feed, &settings.gains(), settings.preload_tolerance);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Theorem 1 on the 6-D embedding (K_P = K_dᵀ, K_d = diag({l}, {l}, {l} N·s/m; {a}, {a}, {a} N·m·s/rad), K_I = {ki}·I; feed row {f:.2e} m/s per N):",
        l = settings.kd_linear,
        a = settings.kd_angular,
        ki = settings.ki,
        f = feed.admittance(),
    );
    let _ = writeln!(
        s,
        "  (12) K_P ≻ 0           λ_min = {:>11.4e}   {}",
        report.kp.margin,
        verdict(&report.kp)
    );
    let _ = writeln!(
        s,
        "  (13) K_I ≻ 0, symm.    λ_min = {:>11.4e}   {}",
        report.ki.margin,
        verdict(&report.ki)
    );
    let _ = writeln!(
        s,
        "  (14) μ̄ = 0             max |b^i| = {:.3e} (tolerance {:.1e})   {}",
        report.max_preload,
        settings.preload_tolerance,
        verdict(&report.preload)
    );
    let (worst, margin) = report.worst_component();
    let passing = report.components.iter().filter(|c| c.holds).count();
    let all = if passing == report.components.len() {
        "holds"
    } else {
        "FAILS"
    };
    let _ = writeln!(
        s,
        "  (15) K_P A^i K_d ⪰ 0   {passing}/{} components; worst i = {worst}, λ_min on the driven axes = {margin:.4e}   {all}",
        report.components.len()
    );
    let _ = writeln!(
        s,
        "verdict: {}",
        if report.holds() {
            "STABLE: every condition of Theorem 1 holds"
        } else {
            "NOT SHOWN STABLE: a condition of Theorem 1 fails (the controller refuses this model without an explicit override)"
        }
    );
    (report, s)
}

/// The dampers, one line each, in engineering units.
pub fn components(
    gmr: &CellGmr,
    report: &StabilityReport<{ shared::gmr::CELL_CAPACITY }>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  i | mean F (N)               | mean M (N·m)            | A: vx/Fx vy/Fy (mm/s/N) | ωx/Mx ωy/My (°/s/N·m) | |b^i| (m/s) | (15) λ_min full / driven"
    );
    let margins = report.components.iter().zip(&report.driven_margins);
    for (i, (c, (cond, driven))) in gmr.components().zip(margins).enumerate() {
        let a = c.admittance();
        let m = c.mean_wrench();
        let _ = writeln!(
            s,
            " {i:>2} | {:>7.2} {:>7.2} {:>7.2} | {:>7.3} {:>7.3} {:>7.3} | {:>10.3} {:>10.3}   | {:>9.2} {:>9.2}   | {:>10.2e} | {:>10.2e} / {:.3e}",
            m[0],
            m[1],
            m[2],
            m[3],
            m[4],
            m[5],
            a[(0, 0)] * 1e3,
            a[(1, 1)] * 1e3,
            a[(2, 3)].to_degrees(),
            a[(3, 4)].to_degrees(),
            c.preload().norm(),
            cond.margin,
            driven,
        );
    }
    s
}

/// What the law commands (unlimited target) for a few probe contact wrenches.
pub fn probes(gmr: &CellGmr, feed: &FeedLaw) -> String {
    let mut s = String::new();
    let law = match AdmittanceLaw::new(gmr.clone(), *feed, TwistLimits::default()) {
        Ok(l) => l,
        Err(e) => return format!("  (no probes: {e})\n"),
    };
    let probes: [(&str, [f32; 3], [f32; 3]); 7] = [
        ("free space", [0.0; 3], [0.0; 3]),
        ("F_x = +2 N", [2.0, 0.0, 0.0], [0.0; 3]),
        ("F_y = -2 N", [0.0, -2.0, 0.0], [0.0; 3]),
        ("M_x = +0.05 N·m", [0.0, 0.0, 5.0], [0.05, 0.0, 0.0]),
        ("M_y = -0.05 N·m", [0.0, 0.0, 5.0], [0.0, -0.05, 0.0]),
        ("F_z = 10 N", [0.0, 0.0, 10.0], [0.0; 3]),
        ("F_z = 25 N", [0.0, 0.0, 25.0], [0.0; 3]),
    ];
    for (name, f, m) in probes {
        let w = Wrench::<Tip>::new(Vector3::from(f), Vector3::from(m));
        match law.target(&w) {
            Ok(t) => {
                let v = t.linear * 1e3;
                let o = t.angular.map(f32::to_degrees);
                let _ = writeln!(
                    s,
                    "  {name:<16} → v = ({:>6.2}, {:>6.2}, {:>6.2}) mm/s   ω = ({:>6.2}, {:>6.2}, {:>5.2}) °/s",
                    v.x, v.y, v.z, o.x, o.y, o.z
                );
            }
            Err(e) => {
                let _ = writeln!(s, "  {name:<16} → no command ({e})");
            }
        }
    }
    s
}

/// The delay-aware check of a compiled model and its feed law against `loop_settings`
/// ([`crate::check::delay_check::check`]), its Jacobian sampled at every component's mean
/// wrench, and its text (printed beside Theorem 1's).
pub fn delay(
    gmr: &CellGmr,
    feed: &FeedLaw,
    loop_settings: &crate::check::loop_settings::LoopSettings,
) -> Result<(crate::check::delay_check::DelayReport, String), crate::check::delay_check::DelayError>
{
    let (loops, margin) = loop_settings.loops()?;
    let probes: Vec<Wrench<Tip>> = gmr
        .components()
        .map(|c| Wrench::from_array(c.mean_wrench()))
        .collect();
    let probe = crate::check::delay_check::JacobianProbe::new(&probes);
    let report = crate::check::delay_check::check(gmr, feed, Some(&probe), &loops, margin)?;
    let text = report.to_string();
    Ok((report, text))
}
