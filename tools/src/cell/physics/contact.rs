//! Where the peg touches the hole: the edge circles of each body (the convex corners
//! of its profile) against the other body's exact signed distance.
//!
//! Along an edge circle the penetration depth is a smooth-enough function of the
//! angle; it is sampled at `SAMPLES` angles, and every sampled local maximum that
//! could reach positive depth (the depth is Lipschitz with the circle's radius, so
//! between samples it can exceed them by at most `radius · Δφ / 2`) is refined by a
//! golden-section search to well under a nanometre, unless the parabola through its
//! three samples puts it more than `MARGIN` away from contact. No facets: a 12.7 mm circle
//! sampled at 24 points would be 8 µm off a true circle between samples; the
//! refinement removes that.

use nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};

use super::geometry::{Geometry, Profile, Region, Solid, expansion, signed_distance};

const SAMPLES: usize = 16;
const REFINE_ITERATIONS: usize = 30;
/// Bumps estimated to stay this far from contact are not refined. The depth along an
/// edge circle is smooth away from the other body's corners, where the parabola's
/// error is far below this; at a corner the samples themselves are this close.
const MARGIN: f64 = 5e-6;
/// Longest time an edge goes without a full search.
const MAX_SCAN_INTERVAL: f64 = 5e-3;
/// Half-width (rad) of the local search around a tracked contact: its angle moves
/// far less than this in one substep.
const TRACK_WINDOW: f64 = 0.03;
const TRACK_ITERATIONS: usize = 16;
/// The longest Newton step (rad) a tracked contact takes in one substep: 127 µm of
/// arc on the peg's rim, far more than a contact moves in one.
const TRACK_REACH: f64 = 0.01;
/// The depth (m) a Newton step must gain for a contact to move: a femtometre, 1e-9
/// of a contact's depth. A contact on a nearly flat bump (a rim lying on a face)
/// stays put rather than chase a peak that moves faster than it can follow
/// (which gains energy: see [`ContactModel::follow`]).
const CONVERGED: f64 = 1e-15;
/// The most Newton steps a tracked contact takes in one substep before the window's
/// search (18 probes) takes over: one or two from a peak that moved a substep's
/// worth, a few more on a corner's ridge.
const NEWTON_STEPS: usize = 6;

/// The most bumps within [`MARGIN`] of contact that an edge follows between full
/// searches (a rim in the bore has one or two; a rim lying nearly flat has a bump at
/// every sample, which the full search handles better).
const MAX_NEAR: usize = 2;

/// An angle along an edge with its cosine and sine.
type Angle = (f64, (f64, f64));

/// What [`ContactModel::track`] remembers between substeps.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    next_scan: Vec<f64>,
    /// Per edge, the contacts' angles.
    tracked: Vec<Vec<Angle>>,
    /// Per edge, the bumps the last full search found within [`MARGIN`] of contact:
    /// followed like contacts, so that the next full search waits for the rest of the
    /// edge's gap instead of theirs (a rim sliding down a chamfer or along the bore
    /// wall has one at all times).
    near: Vec<Vec<Angle>>,
    /// Scratch for the re-found contacts and the near bumps still near (kept to avoid
    /// an allocation per substep).
    found: Vec<Contact>,
    still_near: Vec<Angle>,
}

/// Which edge is in contact.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Feature {
    /// The rim of the peg's tip face.
    PegTipRim,
    /// The upper rim of the peg's tip chamfer (where the chamfer meets the side).
    PegChamferRim,
    /// The hole's top corner (top face to entrance chamfer).
    HoleTopCorner,
    /// The hole's bore corner (entrance chamfer to bore wall): the "entrance edge".
    HoleBoreCorner,
}

/// One contact point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// The edge.
    pub feature: Feature,
    /// Angle along the edge circle (rad), in the frame of the body owning the edge.
    pub angle: f64,
    /// Contact point in the world (on the edge).
    pub point: Vector3<f64>,
    /// Unit normal in the world: the direction in which the hole pushes the peg.
    pub normal: Vector3<f64>,
    /// Penetration depth (m, > 0).
    pub depth: f64,
    /// Length of the depth's gradient: 1 on a face, down to cos 22.5° where the point
    /// sits on a 45° corner's ridge and both faces share it (`CORNER_ROUNDING`). The
    /// penalty force is `k · depth · slope` along `normal`, the potential's gradient.
    pub slope: f64,
    /// `(cos, sin)` of `angle`, kept so that re-finding the contact needs no `sin_cos`.
    unit: (f64, f64),
}

#[derive(Clone, Copy, Debug)]
struct EdgeCircle {
    feature: Feature,
    radius: f64,
    z: f64,
    on_peg: bool,
}

/// An edge circle placed for one pose of the peg, in the frame of the other body's
/// profile (the world's for the peg's edges, the peg's for the hole's): its point at
/// angle φ is `cos φ · x + sin φ · y + centre`. Made once per edge and substep, so
/// that a probe costs two scaled vectors instead of a rotation.
#[derive(Clone, Copy, Debug)]
struct Placed {
    x: Vector3<f64>,
    y: Vector3<f64>,
    centre: Vector3<f64>,
    /// The peg's rotation, which turns a hole edge's normal from the peg frame back.
    rotation: UnitQuaternion<f64>,
}

impl Placed {
    fn new(edge: &EdgeCircle, pose: &Isometry3<f64>) -> Self {
        let (r, z) = (edge.radius, edge.z);
        let rotation = pose.rotation;
        if edge.on_peg {
            Self {
                x: rotation * Vector3::new(r, 0.0, 0.0),
                y: rotation * Vector3::new(0.0, r, 0.0),
                centre: rotation * Vector3::new(0.0, 0.0, z) + pose.translation.vector,
                rotation,
            }
        } else {
            let back = rotation.inverse();
            Self {
                x: back * Vector3::new(r, 0.0, 0.0),
                y: back * Vector3::new(0.0, r, 0.0),
                centre: back * (Vector3::new(0.0, 0.0, z) - pose.translation.vector),
                rotation,
            }
        }
    }

    /// The edge's point at the angle of cosine `c` and sine `s`.
    #[inline(always)]
    fn at(&self, c: f64, s: f64) -> Vector3<f64> {
        self.x * c + self.y * s + self.centre
    }
}

/// The contact query for one peg/hole pair.
#[derive(Clone, Debug)]
pub struct ContactModel {
    geometry: Geometry,
    hole: Profile,
    peg: Profile,
    edges: Vec<EdgeCircle>,
    /// cos and sin of the scan's sample angles.
    unit: [(f64, f64); SAMPLES],
}

impl ContactModel {
    /// The query for `geometry`.
    pub fn new(geometry: Geometry) -> Self {
        let (hole, peg) = geometry.profiles();
        let r = geometry.peg_diameter / 2.0;
        let big_r = geometry.hole_diameter / 2.0;
        let chamfered_peg = geometry.peg_chamfer > 0.0;
        let chamfered_hole = geometry.hole_chamfer > 0.0;
        let mut edges = vec![EdgeCircle {
            feature: Feature::PegTipRim,
            radius: r - geometry.peg_chamfer,
            z: 0.0,
            on_peg: true,
        }];
        if chamfered_peg {
            edges.push(EdgeCircle {
                feature: Feature::PegChamferRim,
                radius: r,
                z: geometry.peg_chamfer,
                on_peg: true,
            });
        }
        if chamfered_hole {
            edges.push(EdgeCircle {
                feature: Feature::HoleTopCorner,
                radius: big_r + geometry.hole_chamfer,
                z: 0.0,
                on_peg: false,
            });
        }
        edges.push(EdgeCircle {
            feature: Feature::HoleBoreCorner,
            radius: big_r,
            z: -geometry.hole_chamfer,
            on_peg: false,
        });
        let step = std::f64::consts::TAU / SAMPLES as f64;
        Self {
            geometry,
            hole,
            peg,
            edges,
            unit: std::array::from_fn(|i| {
                let (s, c) = (i as f64 * step).sin_cos();
                (c, s)
            }),
        }
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// Signed distance of a world point to the hole's material (negative inside).
    pub fn hole_distance(&self, p: &Vector3<f64>) -> f64 {
        signed_distance(&self.geometry, Solid::Hole, &self.hole, p).0
    }

    /// Depth, point and normal of `edge` at `angle`, placed at `at`.
    fn probe(&self, edge: &EdgeCircle, angle: f64, at: &Placed) -> Contact {
        let (s, c) = angle.sin_cos();
        self.probe_at(edge, angle, c, s, at)
    }

    /// [`Self::probe`]'s depth alone (no normal: what the searches compare).
    fn depth(&self, edge: &EdgeCircle, angle: f64, at: &Placed) -> f64 {
        let (s, c) = angle.sin_cos();
        self.depth_at(edge, c, s, at).0
    }

    /// [`Self::depth`] with the angle's cosine and sine given, and the region of the
    /// other body's boundary it is measured to.
    #[inline(always)]
    fn depth_at(&self, edge: &EdgeCircle, c: f64, s: f64, at: &Placed) -> (f64, Region) {
        let p = at.at(c, s);
        let (d, region) = if edge.on_peg {
            signed_distance(&self.geometry, Solid::Hole, &self.hole, &p)
        } else {
            signed_distance(&self.geometry, Solid::Peg, &self.peg, &p)
        };
        (-d, region)
    }

    /// [`Self::probe`] with the angle's cosine and sine given (the scan's table).
    fn probe_at(&self, edge: &EdgeCircle, angle: f64, c: f64, s: f64, at: &Placed) -> Contact {
        self.probe_expanded(edge, angle, c, s, at).0
    }

    /// [`Self::probe_at`] with the depth's first and second derivatives along the
    /// edge (m/rad, m/rad²), from the other body's signed distance to second order
    /// at the point `p(φ) = cos φ · x + sin φ · y + centre`: `d' = −∇s · p'` and
    /// `d'' = −(p'ᵀ H p' + ∇s · p'')`, with `p' = −sin φ · x + cos φ · y` and
    /// `p'' = −(p − centre)`.
    fn probe_expanded(
        &self,
        edge: &EdgeCircle,
        angle: f64,
        c: f64,
        s: f64,
        at: &Placed,
    ) -> (Contact, f64, f64) {
        let p = at.at(c, s);
        let (solid, profile) = if edge.on_peg {
            (Solid::Hole, &self.hole)
        } else {
            (Solid::Peg, &self.peg)
        };
        let e = expansion(&self.geometry, solid, profile, &p);
        let (point, gradient) = if edge.on_peg {
            (p, e.gradient)
        } else {
            // The peg's gradient is the way out of the peg: the hole pushes the opposite way.
            let local = Vector3::new(edge.radius * c, edge.radius * s, edge.z);
            (local, -(at.rotation * e.gradient))
        };
        let slope = gradient.norm();
        let contact = Contact {
            feature: edge.feature,
            angle,
            point,
            normal: gradient / slope,
            depth: -e.value,
            slope,
            unit: (c, s),
        };
        let (tangent, bend) = (at.y * c - at.x * s, at.centre - p);
        // The tangent in the (radial, z) plane, and the part of it around the axis.
        let along = Vector2::new(e.radial.dot(&tangent), tangent.z);
        let around = tangent.x * tangent.x + tangent.y * tangent.y - along.x * along.x;
        let curvature_around = if e.rho > 1e-12 {
            e.gradient_2d.x / e.rho * around
        } else {
            0.0
        };
        let first = e.gradient.dot(&tangent);
        let second = along.dot(&(e.hessian_2d * along)) + curvature_around + e.gradient.dot(&bend);
        (contact, -first, -second)
    }

    /// All contacts of the peg at `pose` (tip frame in the world), appended to `out`:
    /// the full search on every edge.
    pub fn contacts(&self, pose: &Isometry3<f64>, out: &mut Vec<Contact>) {
        let (mut near, mut found) = (Vec::new(), Vec::new());
        for edge in &self.edges {
            self.scan_edge(edge, &Placed::new(edge, pose), out, &mut near, &mut found);
        }
    }

    /// A tracker for [`ContactModel::track`], which will scan every edge first.
    pub fn tracker(&self) -> Tracker {
        Tracker {
            next_scan: vec![f64::NEG_INFINITY; self.edges.len()],
            tracked: vec![Vec::new(); self.edges.len()],
            near: vec![Vec::new(); self.edges.len()],
            found: Vec::new(),
            still_near: Vec::new(),
        }
    }

    /// The contacts at `pose` and simulated `time`, reusing the last substep's: each
    /// edge's known contacts are re-found by a local search around their last angle,
    /// and the edge is searched in full only when, given `speed_bound` (an upper bound
    /// on how fast any point of the peg moves, m/s), its smallest gap elsewhere may
    /// have closed. The result is what [`ContactModel::contacts`] would find.
    pub fn track(
        &self,
        pose: &Isometry3<f64>,
        time: f64,
        speed_bound: f64,
        tracker: &mut Tracker,
        out: &mut Vec<Contact>,
    ) {
        for (k, edge) in self.edges.iter().enumerate() {
            let first = out.len();
            let mut scan = time >= tracker.next_scan[k];
            if !scan && tracker.tracked[k].is_empty() && tracker.near[k].is_empty() {
                continue; // clear of the other body until the next full search
            }
            let at = Placed::new(edge, pose);
            if !scan {
                let (found, still_near) = (&mut tracker.found, &mut tracker.still_near);
                found.clear();
                still_near.clear();
                let mut lost = false;
                for &(angle, unit) in &tracker.tracked[k] {
                    match self.follow(edge, angle, unit, &at) {
                        Some(c) if c.depth > 0.0 => found.push(c),
                        Some(_) => lost = true,
                        // The peak left the window: only a full search finds it now.
                        None => scan = true,
                    }
                }
                for &(angle, unit) in &tracker.near[k] {
                    match self.follow(edge, angle, unit, &at) {
                        // A new contact starts where the full search puts it, at the
                        // bump's deepest point: the re-find's point, short of it, gained
                        // energy as later steps moved it there (a Whitney drop, 1 %).
                        Some(c) if c.depth > 0.0 => scan = true,
                        Some(c) if c.depth > -MARGIN => still_near.push((c.angle, c.unit)),
                        Some(_) => lost = true,
                        None => scan = true,
                    }
                }
                if !scan {
                    merge_runs(found, std::f64::consts::TAU / SAMPLES as f64, out);
                    std::mem::swap(&mut tracker.near[k], still_near);
                    if lost {
                        tracker.next_scan[k] = time; // the contact set changed: look again
                    }
                }
            }
            if scan {
                let gap = self.scan_edge(edge, &at, out, &mut tracker.near[k], &mut tracker.found);
                let interval =
                    ((gap - MARGIN) / speed_bound.max(1e-6)).clamp(0.0, MAX_SCAN_INTERVAL);
                tracker.next_scan[k] = time + interval;
            }
            tracker.tracked[k].clear();
            tracker.tracked[k].extend(out[first..].iter().map(|c| (c.angle, c.unit)));
        }
    }

    /// The full search of one edge, appending its contacts to `out` and up to
    /// [`MAX_NEAR`] bumps within [`MARGIN`] of contact to `near` (cleared first);
    /// returns the smallest gap between the edge and the other body away from those
    /// (m). `found`: scratch.
    fn scan_edge(
        &self,
        edge: &EdgeCircle,
        at: &Placed,
        out: &mut Vec<Contact>,
        near: &mut Vec<Angle>,
        found: &mut Vec<Contact>,
    ) -> f64 {
        near.clear();
        found.clear();
        let step = std::f64::consts::TAU / SAMPLES as f64;
        let reach = edge.radius * step / 2.0;
        let probes: [(f64, Region); SAMPLES] = std::array::from_fn(|i| {
            let (c, s) = self.unit[i];
            self.depth_at(edge, c, s, at)
        });
        let depths = probes.map(|p| p.0);
        let mut gap = f64::INFINITY;
        if depths.iter().all(|d| *d < -reach) {
            // Nowhere on this edge can reach the other body; between samples the
            // depth exceeds them by at most `reach`.
            return depths.iter().map(|d| -d - reach).fold(gap, f64::min);
        }
        for i in 0..SAMPLES {
            let (before, after) = ((i + SAMPLES - 1) % SAMPLES, (i + 1) % SAMPLES);
            let (prev, next) = (depths[before], depths[after]);
            let d = depths[i];
            if d < -reach || d < prev || d < next {
                continue;
            }
            // The parabola through the three samples estimates the bump's peak;
            // a bump whose estimate and sample both stay `MARGIN` clear of contact
            // is not refined (a peg coasting 15 µm from the bore wall has a bump
            // at every sample, none of them a contact). Only where the three samples
            // measure to one face of the other body: across its corner the depth is
            // a kinked ridge the parabola can miss by tens of µm, and near a vertex
            // it is a cone.
            let region = probes[i].1;
            let one_face =
                region % 2 == 1 && probes[before].1 == region && probes[after].1 == region;
            let curvature = prev - 2.0 * d + next;
            let peak = if curvature < 0.0 {
                d - (next - prev).powi(2) / (8.0 * curvature)
            } else {
                d
            };
            if one_face && peak.max(d) < -MARGIN {
                gap = gap.min(-peak.max(d));
                continue;
            }
            let c = self.refine(
                edge,
                i as f64 * step - step,
                i as f64 * step + step,
                at,
                REFINE_ITERATIONS,
            );
            if c.depth > 0.0 {
                found.push(c);
            } else if c.depth > -MARGIN && near.len() < MAX_NEAR {
                near.push((c.angle, c.unit));
            } else {
                gap = gap.min(-c.depth);
            }
        }
        merge_runs(found, step, out);
        gap
    }

    /// Re-finds a contact near its last angle by Newton's method on the depth along
    /// the edge, to where a step would gain less depth than [`CONVERGED`] (on a
    /// corner's rounded ridge, onto the ridge), falling back to a golden-section
    /// search of the window when the bump is not convex there, a step loses depth,
    /// or the peak is beyond [`TRACK_REACH`]. `None` when the peak has left the
    /// window too: a rim lying nearly flat precesses faster than the window per
    /// substep, and the window's edge in its place would be a point short of the
    /// deepest, which the next substep's step towards the peak turns into energy from
    /// nowhere (the chamfered peg's drop on a flat gained 5 % so); a point left short
    /// of the peak does the same, so the steps go on to the peak, not one step
    /// towards it. `unit`: the angle's `(cos, sin)`, as the contact's probe computed
    /// them.
    fn follow(
        &self,
        edge: &EdgeCircle,
        angle: f64,
        (c0, s0): (f64, f64),
        at: &Placed,
    ) -> Option<Contact> {
        let (mut best, mut slope, mut curvature) = self.probe_expanded(edge, angle, c0, s0, at);
        for _ in 0..NEWTON_STEPS {
            if curvature >= 0.0 {
                // Flat (a face on a face): the point stays put. Otherwise not a peak.
                let flat = (slope * TRACK_REACH).abs() < CONVERGED
                    && curvature * TRACK_REACH * TRACK_REACH < CONVERGED;
                if flat {
                    return Some(best);
                }
                break;
            }
            let shift = -slope / curvature;
            // The depth the step would gain, ½|d''|·shift², is negligible.
            if -0.5 * curvature * shift * shift <= CONVERGED {
                return Some(best);
            }
            let next = wrap(best.angle + shift);
            if shift.abs() > TRACK_REACH || angle_gap(next, angle) > TRACK_REACH {
                break;
            }
            // The new angle's cosine and sine by the angle-addition formulas.
            let (sh, ch) = small_sin_cos(shift);
            let (c, s) = best.unit;
            let (v, s1, c1) = self.probe_expanded(edge, next, c * ch - s * sh, s * ch + c * sh, at);
            if v.depth < best.depth {
                break; // not converging: the bump is not the parabola it looks
            }
            (best, slope, curvature) = (v, s1, c1);
        }
        let found = self.refine(
            edge,
            angle - TRACK_WINDOW,
            angle + TRACK_WINDOW,
            at,
            TRACK_ITERATIONS,
        );
        // The search ends within 3e-5 rad of a window edge it ran into.
        (angle_gap(found.angle, angle) < TRACK_WINDOW - 1e-3).then_some(found)
    }

    /// Golden-section search for the deepest point of `edge` in `[a, b]`.
    fn refine(
        &self,
        edge: &EdgeCircle,
        mut a: f64,
        mut b: f64,
        at: &Placed,
        iterations: usize,
    ) -> Contact {
        const INV_PHI: f64 = 0.618_033_988_749_894_8;
        let mut x1 = b - INV_PHI * (b - a);
        let mut x2 = a + INV_PHI * (b - a);
        let mut f1 = self.depth(edge, x1, at);
        let mut f2 = self.depth(edge, x2, at);
        for _ in 0..iterations {
            if f1 > f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - INV_PHI * (b - a);
                f1 = self.depth(edge, x1, at);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + INV_PHI * (b - a);
                f2 = self.depth(edge, x2, at);
            }
        }
        let angle = wrap(0.5 * (a + b));
        self.probe(edge, angle, at)
    }
}

/// Turns the refined maxima of one edge into contacts. Neighbouring maxima (within
/// 1.5 sample steps) belong to one contact region: a single bump keeps its deepest
/// point; a flat run (a face lying on a face, where every sample is a maximum)
/// keeps the points next to its two ends and its deepest point, so a line or area contact is carried
/// by three points instead of one per sample (which would multiply the contact
/// stiffness by the sample count and destabilise the integration).
fn merge_runs(found: &mut [Contact], step: f64, out: &mut Vec<Contact>) {
    let n = found.len();
    if n <= 1 {
        out.extend_from_slice(found); // one bump: its own deepest point
        return;
    }
    found.sort_by(|a, b| a.angle.total_cmp(&b.angle));
    if let [a, b] = found {
        // Two (a wedge's common case): one run, or two apart, as below.
        if angle_gap(a.angle, b.angle) > 1.5 * step {
            out.extend([*a, *b]);
        } else {
            out.push(if a.depth > b.depth { *a } else { *b });
        }
        return;
    }
    // Start the runs after the largest gap, so a run across angle 0 stays whole.
    let gap_after = |i: usize| angle_gap(found[i].angle, found[(i + 1) % n].angle);
    let start = (0..n)
        .max_by(|&a, &b| gap_after(a).total_cmp(&gap_after(b)))
        .map_or(0, |i| (i + 1) % n);
    found.rotate_left(start);
    // Now every run is a contiguous slice (no buffer, no allocation).
    let mut begin = 0;
    for k in 1..=n {
        if k == n || angle_gap(found[k - 1].angle, found[k].angle) > 1.5 * step {
            flush_run(&found[begin..k], out);
            begin = k;
        }
    }
}

/// One run's contacts (see [`merge_runs`]).
fn flush_run(run: &[Contact], out: &mut Vec<Contact>) {
    let Some(deepest) = run
        .iter()
        .copied()
        .max_by(|a, b| a.depth.total_cmp(&b.depth))
    else {
        return;
    };
    if run.len() >= 4 {
        // The run's own ends sit where the edge leaves the face, next to the
        // other body's corner, where the nearest-feature normal is ambiguous:
        // carry the run by the points just inside them.
        let (a, b) = (run[1], run[run.len() - 2]);
        out.push(a);
        if deepest != a && deepest != b {
            out.push(deepest);
        }
        out.push(b);
    } else {
        out.push(deepest);
    }
}

/// `x.rem_euclid(2π)` to the bit, without its `fmod` call for |x| < 2π (where `x % 2π`
/// is `x` exactly): the angles here are all within a turn of [0, 2π).
fn wrap(x: f64) -> f64 {
    const TAU: f64 = std::f64::consts::TAU;
    if x.abs() < TAU {
        if x < 0.0 { x + TAU } else { x }
    } else {
        x.rem_euclid(TAU)
    }
}

/// `(sin x, cos x)` for |x| ≤ [`TRACK_REACH`] by their Taylor series, exact to
/// rounding there (the first terms left out are x⁷/5040 and x⁸/40320).
fn small_sin_cos(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let sin = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0));
    let cos = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0));
    (sin, cos)
}

/// The smaller angle between two angles on a circle.
pub fn angle_gap(a: f64, b: f64) -> f64 {
    let d = wrap(a - b);
    d.min(std::f64::consts::TAU - d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// The depth's derivatives along each edge against central differences of the
    /// depth itself, at random poses of the peg around the entrance (contacts and
    /// near misses, inside corners and off ends), where the depth is smooth at the
    /// difference's scale (the two step sizes agree).
    #[test]
    fn the_depth_derivatives_along_an_edge_match_finite_differences() {
        let model = ContactModel::new(Geometry::default());
        let mut rng = StdRng::seed_from_u64(7);
        let (mut checked, mut ridges) = (0, 0);
        for _ in 0..4000 {
            let tilt = UnitQuaternion::from_euler_angles(
                rng.random_range(-0.06..0.06),
                rng.random_range(-0.06..0.06),
                rng.random_range(-3.2..3.2),
            );
            let tip = Translation3::new(
                rng.random_range(-2.2e-3..2.2e-3),
                rng.random_range(-2.2e-3..2.2e-3),
                rng.random_range(-1.6e-3..0.3e-3),
            );
            let pose = Isometry3::from_parts(tip, tilt);
            // At a random angle of each edge, and at every contact's deepest point
            // (on a corner's ridge where an edge crosses the other body's edge).
            let mut contacts = Vec::new();
            model.contacts(&pose, &mut contacts);
            let random = model
                .edges
                .iter()
                .map(|e| (e, rng.random_range(0.0..std::f64::consts::TAU)));
            let deepest = contacts.iter().filter_map(|c| {
                let edge = model.edges.iter().find(|e| e.feature == c.feature)?;
                Some((edge, c.angle))
            });
            for (edge, angle) in random.collect::<Vec<_>>().into_iter().chain(deepest) {
                let at = Placed::new(edge, &pose);
                let (s, c) = angle.sin_cos();
                let (contact, first, second) = model.probe_expanded(edge, angle, c, s, &at);
                if contact.depth < -50e-6 {
                    continue; // far from both bodies: not where the contacts are followed
                }
                let f = |x: f64| model.depth(edge, x, &at);
                let differences = |h: f64| {
                    let (l, m, r) = (f(angle - h), f(angle), f(angle + h));
                    ((r - l) / (2.0 * h), (l - 2.0 * m + r) / (h * h))
                };
                let (d1, d2) = differences(4e-6);
                let (e1, e2) = differences(2e-6);
                let smooth = (d1 - e1).abs() < 1e-9 + 1e-4 * e1.abs()
                    && (d2 - e2).abs() < 1e-3 + 1e-3 * e2.abs();
                if !smooth {
                    continue;
                }
                checked += 1;
                ridges += usize::from(second.abs() > 1.0);
                assert!(
                    (first - e1).abs() < 1e-9 + 1e-5 * e1.abs(),
                    "{:?} at {angle}: d' {first} vs {e1}",
                    edge.feature
                );
                assert!(
                    (second - e2).abs() < 2e-3 + 1e-3 * e2.abs(),
                    "{:?} at {angle}: d'' {second} vs {e2} (depth {})",
                    edge.feature,
                    contact.depth
                );
            }
        }
        println!("{checked} checked, {ridges} on ridges");
        // Enough of each kind, the rounded corners' steep ridges among them.
        assert!(
            checked > 2000 && ridges > 20,
            "{checked} checked, {ridges} on ridges"
        );
    }

    #[test]
    fn small_sin_cos_is_the_library_one_to_rounding() {
        for i in -100..=100 {
            let x = f64::from(i) * TRACK_REACH / 100.0;
            let (s, c) = small_sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!((s - s0).abs() <= 2e-17 && (c - c0).abs() <= 2.3e-16, "{x}");
        }
    }
}
