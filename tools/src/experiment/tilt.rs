//! What limits tilt at the bore's entrance (issue 22): Whitney's quasi-static prediction
//! for a start's tilt, and an upper bound on what a controller could do from it, an
//! oracle told the peg's true tilt by the physics that rights it.
//!
//! Whitney (D. E. Whitney, "Quasi-static assembly of compliantly supported rigid parts",
//! J. Dyn. Sys., Meas., Control 104(1), 65–77, 1982), planar, rigid, small angles:
//! - a peg tilted by θ in a bore of diameter `D` with diametral clearance `D − d` meets
//!   two-point contact (its trailing lower corner on one wall, its side on the opposite
//!   entrance edge) when that corner is `l` below the entrance edge, with
//!   `l·tan θ = 2R − r(cos θ + sec θ)` (`R`, `r` the radii), `l ≈ cD/θ`, `c = (D − d)/D`
//!   the clearance ratio (`tools/tests/whitney.rs` checks the contact model against it);
//! - at two-point contact the peg can *wedge* (the line between the contact points lies
//!   inside both friction cones, so the contact forces can hold each other in balance
//!   whatever the peg is pushed with) if `l/D < μ`, that is `θ ≳ c/μ`;
//! - otherwise it *jams* only if the applied force and moment at the tip, as
//!   `(f_x, m) = (F_x/F_z, M/(r F_z))`, lie outside the parallelogram with vertices
//!   `(−1/μ, 2λ+1)`, `(1/μ, −1)`, `(1/μ, −(2λ+1))`, `(−1/μ, 1)`, `λ = l/(2rμ)`
//!   ([`inside_parallelogram`]), and slides in inside it.
//!
//! The paper's hole and peg both have 45° chamfers: the peg's corner that meets the wall
//! is its chamfer's upper rim, `peg_chamfer` above the tip face, so the tip's depth at
//! two-point contact is the hole's chamfer, plus `l`, plus the peg's chamfer along the
//! axis ([`two_point_depth`]).
//!
//! The oracle ([`Oracle`], through [`probe`]) adds `ω = −g·τ` to the controller's commanded tip angular
//! velocity each cycle, `τ` the peg's true tilt vector relative to the hole's axis
//! (rotation vector taking the hole's axis to the peg's), through
//! [`crate::experiment::trials::Injection::tip_twist`] on the arm link: a test and analysis
//! facility, nothing in `host` changes. Acting from the trial's start
//! ([`Oracle::FromStart`]) it also rights the peg in free air before contact, a loose
//! bound; [`Oracle::AfterContact`] switches on only at the first cycle at which the
//! physics reports a contact ([`in_contact`]) and stays on ([`ContactLatch`]), a
//! tighter one. The twist is evaluated once per control cycle, on
//! the state of the cycle's last substep, so the latch sees a contact at the first
//! cycle boundary that has one (a touch made and lost within one cycle goes unseen).

use std::cell::RefCell;
use std::rc::Rc;

use nalgebra::{Isometry3, Translation3, Vector3};

use crate::cell::cell_file::VirtualCell;
use crate::cell::misalignment::Misalignment;
use crate::cell::physics::contact::Feature;
use crate::cell::physics::geometry::Geometry;
use crate::cell::physics::sim::Cell;
use crate::cell::wiring::{ArmLink, Layout, PhysicsHook, TipTwist};
use crate::experiment::trials::{self, APPROACH, SENSOR_OFFSET};

/// How far below the bore's entrance edge (the hole's chamfer's lower rim) the peg's
/// lower corner is when a peg tilted by `tilt` rad, that corner on one wall, touches the
/// opposite entrance edge with its side: Whitney's `l`, from
/// `l·tan θ = 2R − r(cos θ + sec θ)`, m. `None` for no tilt (no two-point contact) or
/// a tilt at which the peg does not fit into the bore (`r(cos θ + sec θ) ≥ 2R`).
pub fn two_point_insertion(geometry: &Geometry, tilt: f64) -> Option<f64> {
    let theta = tilt.abs();
    let (big_r, r) = (geometry.hole_diameter / 2.0, geometry.peg_diameter / 2.0);
    let gap = 2.0 * big_r - r * (theta.cos() + 1.0 / theta.cos());
    (theta > 0.0 && theta < std::f64::consts::FRAC_PI_2 && gap > 0.0).then(|| gap / theta.tan())
}

/// The tip centre's depth below the hole's top face at two-point contact, m: the hole's
/// chamfer, [`two_point_insertion`], and the peg's chamfer along the tilted axis.
pub fn two_point_depth(geometry: &Geometry, tilt: f64) -> Option<f64> {
    two_point_insertion(geometry, tilt)
        .map(|l| geometry.hole_chamfer + l + geometry.peg_chamfer * tilt.cos())
}

/// Whitney's jamming diagram: whether the applied ratios `f_x = F_x/F_z` and
/// `m = M/(r F_z)` (moment about the tip, positive when it straightens the peg) lie
/// inside the parallelogram of two-point contact at `lambda = l/(2rμ)`, where the peg
/// slides in (outside it jams): `|f_x| ≤ 1/μ` and `|m + (λ + 1)μ f_x| ≤ λ`.
pub fn inside_parallelogram(friction: f64, lambda: f64, f_x: f64, m: f64) -> bool {
    f_x.abs() <= 1.0 / friction && (m + (lambda + 1.0) * friction * f_x).abs() <= lambda
}

/// Whitney's prediction for one start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WhitneyPrediction {
    /// The tilt it is for, rad.
    pub tilt: f64,
    /// `c = (D − d)/D`.
    pub clearance_ratio: f64,
    /// [`two_point_insertion`], m.
    pub two_point_insertion: Option<f64>,
    /// [`two_point_depth`], m.
    pub two_point_depth: Option<f64>,
    /// The small-angle wedging threshold `c/μ`, rad.
    pub wedge_tilt: f64,
    /// Whether the peg can wedge at two-point contact: `l < μD`.
    pub wedge_possible: bool,
    /// The jamming diagram's `λ = l/(2rμ)` at two-point contact.
    pub lambda: Option<f64>,
}

/// Whitney's prediction for a peg tilted by `tilt` rad in `geometry` with Coulomb
/// friction `friction` (see the module docs).
pub fn whitney(geometry: &Geometry, friction: f64, tilt: f64) -> WhitneyPrediction {
    let clearance_ratio = geometry.clearance() / geometry.hole_diameter;
    let l = two_point_insertion(geometry, tilt);
    WhitneyPrediction {
        tilt,
        clearance_ratio,
        two_point_insertion: l,
        two_point_depth: two_point_depth(geometry, tilt),
        wedge_tilt: clearance_ratio / friction,
        wedge_possible: l.is_some_and(|l| l < friction * geometry.hole_diameter),
        lambda: l.map(|l| l / (geometry.peg_diameter * friction)),
    }
}

/// Whitney's ratios `(f_x, m)` of the force and moment applied to the peg at its tip,
/// from the load the sensor reads moved to the tip (`force`, `torque`: the
/// environment's wrench on the peg, tip frame, z up the peg), the peg leaning towards
/// `lean` (unit, the tip frame's x–y plane) and of radius `radius`. `None` when the
/// axial load does not push the peg up (no push into the hole).
pub fn whitney_ratios(
    force: Vector3<f64>,
    torque: Vector3<f64>,
    lean: Vector3<f64>,
    radius: f64,
) -> Option<(f64, f64)> {
    // Applied = −load; the push F_z = −applied_z = load_z; the straightening moment is
    // about −(z × lean).
    let f_z = force.z;
    (f_z > 0.0).then(|| {
        let f_x = -force.dot(&lean) / f_z;
        let m = torque.dot(&Vector3::z().cross(&lean)) / (radius * f_z);
        (f_x, m)
    })
}

/// The peg's tilt vector relative to the hole's axis: the rotation vector (hole frame,
/// rad) taking the hole's axis `z` to the peg's.
pub fn tilt_vector(cell: &Cell) -> Vector3<f64> {
    let axis = cell.peg_pose().rotation * Vector3::z();
    let cross = Vector3::z().cross(&axis);
    let sin = cross.norm();
    if sin == 0.0 {
        return Vector3::zeros();
    }
    cross * (sin.atan2(axis.z) / sin)
}

/// Whether and when the oracle acts in a run ([`probe`], [`run`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Oracle {
    /// Never: the normal run, probed only.
    Off,
    /// `ω = −g·τ` at gain `g` (rad/s per rad) from the trial's start, through the free
    /// approach too: a loose upper bound.
    FromStart(f64),
    /// `ω = −g·τ` at gain `g` from the first cycle at which the physics reports a
    /// contact ([`in_contact`]) on, latched ([`ContactLatch`]): a tighter bound.
    AfterContact(f64),
}

impl Oracle {
    /// The angular velocity it adds (rad/s, hole frame) for the peg's true tilt vector
    /// `tilt` when the contact latch is `touched`: `−g·τ` when it acts, zero otherwise.
    pub fn twist(self, tilt: Vector3<f64>, touched: bool) -> [f64; 3] {
        let g = match self {
            Oracle::Off => return [0.0; 3],
            Oracle::FromStart(g) => g,
            Oracle::AfterContact(_) if !touched => return [0.0; 3],
            Oracle::AfterContact(g) => g,
        };
        let w = -g * tilt;
        [w.x, w.y, w.z]
    }
}

/// Whether the physics reports any contact between peg and hole (the last substep's
/// contact list is non-empty).
pub fn in_contact(cell: &Cell) -> bool {
    !cell.contacts().is_empty()
}

/// A latch: off until the first contact it is told of, on from then on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ContactLatch {
    on: bool,
}

impl ContactLatch {
    /// Takes this cycle's `contact` and returns whether the latch is on (it is from
    /// the first cycle with a contact on, whatever follows).
    pub fn update(&mut self, contact: bool) -> bool {
        self.on |= contact;
        self.on
    }
}

/// What [`probe`] saw of the peg over a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Probe {
    /// The largest true tilt, rad.
    pub max_tilt: f64,
    /// The true tilt when the tip first passed the bore's entrance (both chamfers), rad.
    pub tilt_at_entrance: Option<f64>,
    /// The true tilt at the end, rad.
    pub final_tilt: f64,
    /// The contacts at the end: feature, normal force (N) and point (hole frame, m).
    /// An edge on an edge appears twice, once from each body's edge, at one point.
    pub final_contacts: Vec<(Feature, f64, Vector3<f64>)>,
    /// The peg's lean at the end: where its top points, hole frame x–y (unit, or zero).
    pub final_lean: Vector3<f64>,
    /// The first cycle at which the physics reported a contact ([`in_contact`]): the
    /// simulated time (s) and the peg's true tilt then (rad). An
    /// [`Oracle::AfterContact`] switches on there.
    pub first_contact: Option<(f64, f64)>,
}

/// A twist that records the peg's true tilt each cycle into the returned [`Probe`] and
/// adds `oracle`'s righting twist (`ω = −g·τ`) when it acts (nothing, bit for bit, when
/// it does not: [`Oracle::Off`], or [`Oracle::AfterContact`] before contact).
pub fn probe(oracle: Oracle) -> (TipTwist, Rc<RefCell<Probe>>) {
    let seen = Rc::new(RefCell::new(Probe::default()));
    let out = seen.clone();
    let mut latch = ContactLatch::default();
    let twist: TipTwist = Box::new(move |cell: &Cell| {
        let tau = tilt_vector(cell);
        let mut p = seen.borrow_mut();
        let tilt = tau.norm();
        let touched = latch.update(in_contact(cell));
        if touched && p.first_contact.is_none() {
            p.first_contact = Some((cell.time(), tilt));
        }
        p.max_tilt = p.max_tilt.max(tilt);
        p.final_tilt = tilt;
        let g = &cell.config().geometry;
        if p.tilt_at_entrance.is_none() && cell.insertion_depth() >= g.hole_chamfer + g.peg_chamfer
        {
            p.tilt_at_entrance = Some(tilt);
        }
        p.final_contacts.clear();
        p.final_contacts.extend(
            cell.contacts()
                .iter()
                .map(|c| (c.contact.feature, c.normal_force, c.contact.point)),
        );
        let axis = cell.peg_pose().rotation * Vector3::z();
        p.final_lean = Vector3::new(axis.x, axis.y, 0.0)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::zeros);
        oracle.twist(tau, touched)
    });
    (twist, out)
}

/// The oracle's gain chosen for the `paper` profile's arm, rad/s per rad: the arm's
/// rotational velocity loop is first order with `τ_a = J/K_P` (0.05 kg·m² / 1 N·m·s/rad
/// = 50 ms), so `ω = −gθ` through it is `τ_a θ̈ + θ̇ + gθ = 0`, critically damped at
/// `g = 1/(4τ_a)` = 5 /s: 1° righted to 0.1° in about 0.8 s without overshoot
/// ([`righting_response`] measures it).
pub const RIGHTING_GAIN: f64 = 5.0;

/// The critically damped oracle gain `1/(4τ_a)` of a `paper` cell's arm (`None` on a
/// robot without one).
pub fn critical_gain(cell: &VirtualCell) -> Option<f64> {
    match cell.robot {
        crate::cell::robot::RobotProfile::Paper(arm) => {
            (arm.kp.1 > 0.0).then(|| arm.kp.1 / (4.0 * arm.inertia))
        }
        crate::cell::robot::RobotProfile::J519 { .. } => None,
    }
}

/// The oracle alone rights a peg tilted by `tilt` rad (about the hole's y), 50 mm above
/// the hole on `cell`'s `paper` arm, with the robot's setpoint held: the true tilt about
/// y every cycle for `duration` s, `(time s, tilt rad)` (negative: past upright). `None`
/// without an arm (`j519`).
pub fn righting_response(
    cell: &VirtualCell,
    righting: f64,
    tilt: f64,
    duration: f64,
) -> Option<Vec<(f64, f64)>> {
    use host::controller::Motion;
    crate::cell::robot::RobotProfile::fanuc(&cell.robot)
        .is_none()
        .then_some(())?;
    let physics = cell.robot.apply(cell.physics);
    let start = Misalignment {
        offset: [0.0, 0.0],
        tilt: [0.0, tilt],
    };
    let home = Isometry3::identity();
    let sensor_in_flange = Layout::sensor_on_flange(SENSOR_OFFSET);
    let tip_home =
        home * sensor_in_flange * Translation3::new(0.0, 0.0, -physics.geometry.peg_length);
    let layout = Layout {
        hole_in_world: tip_home * start.tip_in_hole(50e-3).inverse(),
        sensor_in_flange,
    };
    let cycle = cell.robot.cycle();
    let mut hook = PhysicsHook::new(physics, layout, &home, cycle);
    hook.settle(0.2);
    let physics_cell = hook.cell();
    let (twist, _) = probe(Oracle::FromStart(righting));
    let mut arm = ArmLink::new(&hook, cycle).with_tip_twist(twist);
    let held = arm.start().ok()?.flange;
    let steps = (duration / cycle).round() as usize;
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        arm.send(&held).ok()?;
        arm.next().ok()?;
        let c = physics_cell.lock().unwrap_or_else(|e| e.into_inner());
        out.push(((k + 1) as f64 * cycle, tilt_vector(&c).y));
    }
    Some(out)
}

/// One run of a start, normal or with the oracle.
#[derive(Clone, Debug)]
pub struct TiltRun {
    /// How the controller ended (`success`, `jam`, `abort`, `timeout`).
    pub outcome: &'static str,
    /// Whether it inserted to the depth asked.
    pub inserted: bool,
    /// The tip's true depth at the end, m.
    pub true_depth: f64,
    /// The peg's true tilt over the run.
    pub probe: Probe,
    /// Whitney's ratios `(f_x, m)` of the last cycle's tip load ([`whitney_ratios`]).
    pub end_ratios: Option<(f64, f64)>,
}

/// Runs `gmr` from `start` on `cell` at the paper's task settings
/// ([`crate::experiment::calibration::trial`]), with `oracle` ([`Oracle::Off`]: the normal run,
/// probed only), judged inserted at `depth` m.
pub fn run(
    gmr: &shared::gmr::CellGmr,
    cell: &VirtualCell,
    start: &Misalignment,
    oracle: Oracle,
    depth: f64,
) -> Result<TiltRun, trials::CellError> {
    let (twist, seen) = probe(oracle);
    let injection = trials::Injection {
        tip_twist: Some(twist),
        ..trials::Injection::default()
    };
    let trial = crate::experiment::calibration::trial(gmr, cell, start, injection)?;
    let probe = seen.borrow().clone();
    // The start's lean (where the peg's top points, hole frame ≈ tip frame at ~1°).
    let axis = start.tip_in_hole(APPROACH).rotation * Vector3::z();
    let lean = Vector3::new(axis.x, axis.y, 0.0);
    let end_ratios = trial.report.trace.last().and_then(|r| {
        let lean = lean.try_normalize(1e-12)?;
        let w = &r.tip_wrench;
        whitney_ratios(
            w.force.map(f64::from),
            w.torque.map(f64::from),
            lean,
            cell.physics.geometry.peg_diameter / 2.0,
        )
    });
    Ok(TiltRun {
        outcome: trial.report.outcome.name(),
        inserted: trial.inserted(depth),
        true_depth: trial.true_depth,
        probe,
        end_ratios,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn paper() -> Geometry {
        Geometry::default()
    }

    #[test]
    fn two_point_insertion_is_whitneys_by_hand() {
        // D = 25.400 mm, d = 25.370 mm: 2R − r(cos θ + sec θ) at θ = 1°:
        // cos 1° + sec 1° = 0.999847695 + 1.000152328 = 2.000000023,
        // 25.400 − 12.685 × 2.000000023 = 0.0299997 mm; tan 1° = 0.017455065:
        // l = 1.71869 mm (the test of the contact model measured 1.7187 mm).
        let l = two_point_insertion(&paper(), 1f64.to_radians()).unwrap();
        assert!((l - 1.71869e-3).abs() < 1e-8, "{l}");
        // Small angles: l ≈ (D − d)/θ = 0.030 / 0.0043633 = 6.8755 mm at 0.25°.
        let l = two_point_insertion(&paper(), 0.25f64.to_radians()).unwrap();
        assert!((l - 6.8755e-3).abs() < 1e-7, "{l}");
        // The tip's depth: 1 mm chamfer + l + 1 mm × cos θ.
        let d = two_point_depth(&paper(), 1f64.to_radians()).unwrap();
        assert!((d - (1e-3 + 1.71869e-3 + 1e-3 * 1f64.to_radians().cos())).abs() < 1e-8);
        // No tilt; or one so large that cos θ + sec θ ≥ 2R/r = 2.002365 (θ⁴/4 ≈ 0.002365,
        // about 17.9°): the corner on one wall and the side on the other edge do not fit.
        assert_eq!(two_point_insertion(&paper(), 0.0), None);
        assert!(two_point_insertion(&paper(), 17.0f64.to_radians()).is_some());
        assert_eq!(two_point_insertion(&paper(), 19f64.to_radians()), None);
    }

    #[test]
    fn the_chamfered_pegs_two_point_depth_is_the_contact_models() {
        // The paper's peg (1 mm chamfer): its chamfer's upper rim on the left wall, the
        // depth at which the hole's entrance edge first touches the peg, by bisection on
        // the contact model as tests/whitney.rs does for the sharp peg.
        use crate::cell::physics::contact::ContactModel;
        use nalgebra::UnitQuaternion;
        let g = paper();
        let model = ContactModel::new(g);
        let (big_r, r) = (g.hole_diameter / 2.0, g.peg_diameter / 2.0);
        for theta_deg in [0.5f64, 1.0, 2.0, 3.0] {
            let theta = theta_deg.to_radians();
            // The tip frame whose rim centre (cp up the axis) is at depth `z` below the
            // top face with the rim's trailing point on the −x wall.
            let pose = |depth: f64| {
                let rot = UnitQuaternion::from_euler_angles(0.0, theta, 0.0);
                let rim = Vector3::new(-big_r + r * theta.cos(), 0.0, -depth);
                let tip = rim - rot * Vector3::new(0.0, 0.0, g.peg_chamfer);
                Isometry3::from_parts(Translation3::from(tip), rot)
            };
            let touches = |depth: f64| {
                let mut out = Vec::new();
                model.contacts(&pose(depth), &mut out);
                out.iter().any(|c| c.feature == Feature::HoleBoreCorner)
            };
            let (mut lo, mut hi) = (g.hole_chamfer, g.hole_chamfer + 0.02);
            assert!(!touches(lo) && touches(hi), "{theta_deg}°");
            while hi - lo > 1e-9 {
                let mid = 0.5 * (lo + hi);
                if touches(mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let tip_depth = hi + g.peg_chamfer * theta.cos();
            let expected = two_point_depth(&g, theta).unwrap();
            assert!(
                (tip_depth - expected).abs() < 1e-7,
                "{theta_deg}°: model {tip_depth} vs {expected}"
            );
        }
    }

    #[test]
    fn wedging_needs_more_tilt_than_c_over_mu() {
        // c = 0.030/25.4 = 1.1811e-3; μ = 0.3: c/μ = 3.937e-3 rad = 0.2256°. At 0.2° l =
        // 0.030/tan 0.2° = 8.594 mm > μD = 7.62 mm: no wedging; at 0.25° l = 6.8755 mm <
        // 7.62 mm: wedging possible.
        let g = paper();
        let p = whitney(&g, 0.3, 0.2f64.to_radians());
        assert!((p.clearance_ratio - 1.181102e-3).abs() < 1e-9);
        assert!((p.wedge_tilt.to_degrees() - 0.22557).abs() < 1e-4);
        assert!(!p.wedge_possible);
        let p = whitney(&g, 0.3, 0.25f64.to_radians());
        assert!(p.wedge_possible);
        // λ = l/(2rμ) = 6.8755 / (25.37 × 0.3) = 0.90336.
        assert!((p.lambda.unwrap() - 0.90336).abs() < 1e-4);
    }

    #[test]
    fn the_parallelogram_has_whitneys_vertices() {
        let (mu, lambda) = (0.3, 0.5);
        // The vertices (−1/μ, 2λ+1), (1/μ, −1), (1/μ, −(2λ+1)), (−1/μ, 1) lie on it
        // (inside up to rounding), the centre inside, beyond them outside.
        let eps = 1e-9;
        for (f, m) in [
            (-1.0 / mu + eps, 2.0 * lambda + 1.0 - eps),
            (1.0 / mu - eps, -1.0 - eps),
            (1.0 / mu - eps, -(2.0 * lambda + 1.0) + eps),
            (-1.0 / mu + eps, 1.0 + eps),
            (0.0, 0.0),
            (0.0, lambda - eps),
            (0.0, -lambda + eps),
        ] {
            assert!(inside_parallelogram(mu, lambda, f, m), "({f}, {m})");
        }
        for (f, m) in [(0.0, lambda + 1e-6), (0.0, -lambda - 1e-6), (3.5, -1.5)] {
            assert!(!inside_parallelogram(mu, lambda, f, m), "({f}, {m})");
        }
    }

    #[test]
    fn the_ratios_take_whitneys_signs() {
        // A peg leaning to +x, trailing corner on the −x wall: the load pushes it up
        // (F_z 10 N) and to +x (the wall pushes its corner towards the axis: applied
        // −x, f_x = −0.2), and a load moment about +y (tilting it further: applied about
        // −y straightens, m = M/(rF_z) with M = 0.0127 N·m, r = 12.7 mm: m = 0.1).
        let (f_x, m) = whitney_ratios(
            Vector3::new(2.0, 0.0, 10.0),
            Vector3::new(0.0, 0.0127, 0.0),
            Vector3::x(),
            0.0127,
        )
        .unwrap();
        assert!(
            (f_x + 0.2).abs() < 1e-12 && (m - 0.1).abs() < 1e-12,
            "{f_x} {m}"
        );
        assert_eq!(
            whitney_ratios(Vector3::zeros(), Vector3::zeros(), Vector3::x(), 0.01),
            None
        );
    }

    #[test]
    fn the_after_contact_twist_is_zero_before_contact_and_latches() {
        // The twist `probe` adds, cycle by cycle: in contact or not, and the tilt; the
        // twist is −5·tilt once latched, zero before; off, never; from the start, always.
        let tau = |y: f64| Vector3::new(0.0, y, 0.0);
        let cycles = [(false, 0.02), (false, 0.01), (true, 0.01), (false, 0.004)];
        let run = |oracle: Oracle| {
            let mut latch = ContactLatch::default();
            cycles
                .iter()
                .map(|&(contact, y)| oracle.twist(tau(y), latch.update(contact))[1])
                .collect::<Vec<f64>>()
        };
        assert_eq!(run(Oracle::AfterContact(5.0)), [0.0, 0.0, -0.05, -0.02]);
        assert_eq!(run(Oracle::FromStart(5.0)), [-0.1, -0.05, -0.05, -0.02]);
        assert_eq!(run(Oracle::Off), [0.0; 4]);
    }

    #[test]
    fn the_oracle_rights_one_degree_without_overshoot() {
        let cell = VirtualCell::shipped("paper").unwrap();
        let g = critical_gain(&cell).unwrap();
        assert!((g - RIGHTING_GAIN).abs() < 1e-9, "{g}");
        let theta = 1f64.to_radians();
        let r = righting_response(&cell, RIGHTING_GAIN, theta, 1.5).unwrap();
        let at = |t: f64| r.iter().find(|(s, _)| *s >= t).map(|p| p.1).unwrap();
        // Critically damped, a double root at 1/(2τ_a) = 10 /s: (1 + 10t)·e^(−10t) of the
        // start, 0.10 at 0.39 s, 0.017 at 0.6 s, 5e-4 at 1 s. Held to 0.05 at 0.6 s and
        // 0.01 at 1 s (the chain and the arm's K_I add a little), and the tilt never
        // grows nor swings past upright by more than 1 % of the start (no ringing).
        for (t, share) in [(0.6, 0.05), (1.0, 0.01)] {
            assert!(
                at(t).abs() < share * theta,
                "{t} s: {}°",
                at(t).to_degrees()
            );
        }
        assert!(
            r.iter()
                .all(|p| p.1 <= theta * 1.001 && p.1 > -0.01 * theta)
        );
    }
}
