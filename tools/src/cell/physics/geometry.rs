//! Exact geometry of a chamfered peg and a chamfered bore.
//!
//! Both bodies are solids of revolution whose profiles are polylines in the
//! half-plane (ρ, z) (ρ = distance from the body's axis). The signed distance of a
//! 3-D point to such a solid is the 2-D signed distance of its (ρ, z) to the
//! profile: exact, with no mesh, so the 15 µm radial clearance is resolved to
//! rounding. Contacts (see `contact`) happen where an edge circle of one body (a
//! convex corner of its profile) enters the other body.
//!
//! World frame: the hole's axis is z, its top face is z = 0, the bore goes down to
//! z = −depth. Peg frame: origin at the centre of the peg's tip face, z up the peg
//! (the tip frame of `shared::frames`).

use nalgebra::{Matrix2, Vector2, Vector3};

/// Peg and hole dimensions (m). Defaults: the paper's test bed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    /// Peg diameter (25.370 mm).
    pub peg_diameter: f64,
    /// Peg length from tip face to the sensor flange side.
    pub peg_length: f64,
    /// Peg tip chamfer (45°) width (1 mm: [P] "both machined ... with 1.0mm chamfers");
    /// 0 for a sharp tip.
    pub peg_chamfer: f64,
    /// Hole (bore) diameter (25.400 mm).
    pub hole_diameter: f64,
    /// Hole entrance chamfer (45°) width (1 mm).
    pub hole_chamfer: f64,
    /// Bore depth from the top face to the bottom.
    pub hole_depth: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Self {
            peg_diameter: 25.370e-3,
            peg_length: 60e-3,
            peg_chamfer: 1.0e-3,
            hole_diameter: 25.400e-3,
            hole_chamfer: 1.0e-3,
            hole_depth: 30e-3,
        }
    }
}

impl Geometry {
    /// Diametral clearance `D − d`.
    pub fn clearance(&self) -> f64 {
        self.hole_diameter - self.peg_diameter
    }

    /// The hole as a profile, and the peg as a profile.
    pub fn profiles(&self) -> (Profile, Profile) {
        let big_r = self.hole_diameter / 2.0;
        let c = self.hole_chamfer;
        let far = big_r * 100.0;
        let hole = Profile::new(&[
            [far, 0.0],
            [big_r + c, 0.0],
            [big_r, -c],
            [big_r, -self.hole_depth],
            [0.0, -self.hole_depth],
        ]);
        let r = self.peg_diameter / 2.0;
        let cp = self.peg_chamfer;
        let mut peg = vec![[0.0, 0.0], [r - cp, 0.0]];
        if cp > 0.0 {
            peg.push([r, cp]);
        }
        peg.extend([[r, self.peg_length], [0.0, self.peg_length]]);
        (hole, Profile::new(&peg))
    }
}

/// A polyline in the (ρ, z) half-plane bounding a solid of revolution.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    points: Vec<Vector2<f64>>,
    /// Per segment: start, direction `b − a`, `1/|b − a|²`, and the unit right-hand
    /// normal, precomputed for the hot loop of `two_nearest`.
    segments: Vec<Segment>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    start: Vector2<f64>,
    along: Vector2<f64>,
    inv_len2: f64,
    normal: Vector2<f64>,
}

impl Segment {
    /// The segment's point nearest to `q`.
    fn foot(&self, q: Vector2<f64>) -> Vector2<f64> {
        let t = ((q - self.start).dot(&self.along) * self.inv_len2).clamp(0.0, 1.0);
        self.start + self.along * t
    }
}

/// A segment's index and squared distance.
type Candidate = (usize, f64);

/// A function of (ρ, z) near a point: its value, gradient and Hessian.
type Local = (f64, Vector2<f64>, Matrix2<f64>);

impl Profile {
    fn new(points: &[[f64; 2]]) -> Self {
        let points: Vec<Vector2<f64>> = points.iter().map(|p| Vector2::new(p[0], p[1])).collect();
        let segments = points
            .windows(2)
            .map(|w| {
                let along = w[1] - w[0];
                Segment {
                    start: w[0],
                    along,
                    inv_len2: 1.0 / along.norm_squared(),
                    normal: Vector2::new(along.y, -along.x).normalize(),
                }
            })
            .collect();
        Self { points, segments }
    }

    /// The profile's vertices.
    pub fn vertices(&self) -> &[Vector2<f64>] {
        &self.points
    }

    /// The distance from `q` to segment `i` (`d2`: its square) to second order: value,
    /// gradient (the unit direction from the segment's nearest point to `q`) and
    /// Hessian, 0 off a face and `(I − u uᵀ)/d` off an end (the distance to a point).
    fn distance_expansion(&self, q: Vector2<f64>, (i, d2): Candidate) -> Local {
        let seg = &self.segments[i];
        let d = d2.sqrt();
        if d <= 1e-15 {
            // On the boundary itself, take the segment's normal (right-hand side).
            return (d, seg.normal, Matrix2::zeros());
        }
        let u = (q - seg.foot(q)) / d;
        let t = (q - seg.start).dot(&seg.along) * seg.inv_len2;
        let hessian = if t > 0.0 && t < 1.0 {
            Matrix2::zeros()
        } else {
            (Matrix2::identity() - u * u.transpose()) / d
        };
        (d, u, hessian)
    }

    /// The nearest and second-nearest segments by squared distance (square roots and
    /// directions only for what is kept).
    fn two_nearest(&self, q: Vector2<f64>) -> (Candidate, Candidate) {
        // The profiles have 3 or 4 segments: a fixed count lets the loop unroll.
        let segments = self.segments.as_slice();
        if let Ok(four) = <&[Segment; 4]>::try_from(segments) {
            two_nearest(four.iter(), q)
        } else if let Ok(three) = <&[Segment; 3]>::try_from(segments) {
            two_nearest(three.iter(), q)
        } else {
            two_nearest(segments.iter(), q)
        }
    }

    /// The signed distance alone (negative `inside`), as [`expansion`] gives it, with
    /// the [`Region`] of the boundary it is measured to.
    #[inline(always)] // the region is dead code where only the distance is used
    fn signed_distance(&self, q: Vector2<f64>, inside: bool) -> (f64, Region) {
        let (best, second) = self.two_nearest(q);
        if inside && in_corner_zone(best, second) {
            // The vertex between the two faces stands for the region (neither face's
            // smooth distance).
            let depth = smooth_min(best.1.sqrt(), second.1.sqrt()).0;
            return (-depth, 2 * best.0.max(second.0));
        }
        let d = best.1.sqrt();
        let seg = &self.segments[best.0];
        let t = (q - seg.start).dot(&seg.along) * seg.inv_len2;
        let region = if t <= 0.0 {
            2 * best.0
        } else if t >= 1.0 {
            2 * best.0 + 2
        } else {
            2 * best.0 + 1
        };
        (if inside { -d } else { d }, region)
    }
}

/// Which part of a profile's boundary a distance is measured to: `2i` the vertex `i`,
/// `2i + 1` the inside of segment `i` (a corner zone counts as its vertex). Within one
/// segment's region the signed distance is the smooth distance to that segment's
/// line; where a point crosses from one region to another at a convex corner it is
/// the smaller of two faces' distances, a ridge with a kink that no parabola through
/// samples either side of it sees.
pub type Region = usize;

/// [`Profile::two_nearest`] over `segments`.
#[inline(always)]
fn two_nearest<'a>(
    segments: impl Iterator<Item = &'a Segment>,
    q: Vector2<f64>,
) -> (Candidate, Candidate) {
    let (mut best, mut second) = ((usize::MAX, f64::INFINITY), (usize::MAX, f64::INFINITY));
    for (i, seg) in segments.enumerate() {
        let d2 = (q - seg.foot(q)).norm_squared();
        if d2 < best.1 {
            second = best;
            best = (i, d2);
        } else if d2 < second.1 {
            second = (i, d2);
        }
    }
    if best.0 == usize::MAX {
        // Nothing nearer than infinity: the query is not finite (a state that diverged).
        // The NaN distance passes on to the sensor, which the controller refuses,
        // instead of an index out of bounds.
        return ((0, f64::NAN), (0, f64::NAN));
    }
    (best, second)
}

/// Whether the second-nearest face counts: next to the nearest, and both within
/// [`CORNER_ZONE`].
fn in_corner_zone(best: Candidate, second: Candidate) -> bool {
    best.0.abs_diff(second.0) == 1 && second.1 <= CORNER_ZONE * CORNER_ZONE
}

/// Depth of the zone inside a corner where a point is near both faces: far deeper
/// than contact penetrations (about 1 µm) and [`CORNER_ROUNDING`], far shallower
/// than the features (chamfers of 1 mm).
pub const CORNER_ZONE: f64 = 20e-6;

/// Width (m) over which the depth inside a corner passes from one face's distance to
/// the other's. Inside a convex corner the depth is the smaller of the two faces'
/// distances, a ridge whose gradient (the contact normal) jumps from one face's normal
/// to the other's across the corner's bisector, and an edge crossing the corner finds
/// its deepest point exactly on that ridge. A penalty force there is only conservative
/// with the gradient of the depth the search maximised: the smooth minimum gives a
/// depth with a continuous gradient, the blend of the two normals by how far each
/// face's distance is the smaller. The ridge is lowered by at most a quarter of this
/// where the two distances are equal: 0.25 µm, a sixth of a 10 N contact's depth.
pub const CORNER_ROUNDING: f64 = 1e-6;

/// The smooth minimum of two depths (the quadratic one: the plain minimum once they
/// differ by [`CORNER_ROUNDING`]) and the weight of `a` in its gradient.
pub fn smooth_min(a: f64, b: f64) -> (f64, f64) {
    let e = CORNER_ROUNDING;
    let h = (e - (a - b).abs()).max(0.0) / e;
    let weight = (0.5 + 0.5 * (b - a) / e).clamp(0.0, 1.0);
    (a.min(b) - h * h * e / 4.0, weight)
}

/// A point in a body's own frame as (ρ, z), with the unit radial direction.
pub fn to_profile_coords(p: &Vector3<f64>) -> (Vector2<f64>, Vector3<f64>) {
    let rho = profile_point(p).x;
    let radial = if rho > 1e-15 {
        Vector3::new(p.x / rho, p.y / rho, 0.0)
    } else {
        Vector3::x()
    };
    (Vector2::new(rho, p.z), radial)
}

/// A point in a body's own frame as (ρ, z).
fn profile_point(p: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new((p.x * p.x + p.y * p.y).sqrt(), p.z)
}

/// A (ρ, z) direction turned back into 3-D at the given radial direction.
pub fn from_profile_direction(d: &Vector2<f64>, radial: &Vector3<f64>) -> Vector3<f64> {
    radial * d.x + Vector3::z() * d.y
}

/// Air: above the hole's top face, or inside its cavity (under the chamfer or bore
/// wall), for a point in the hole's (ρ, z).
fn in_hole_air(geometry: &Geometry, q: Vector2<f64>) -> bool {
    let big_r = geometry.hole_diameter / 2.0;
    let c = geometry.hole_chamfer;
    let wall = if q.y >= -c { big_r + c + q.y } else { big_r };
    q.y > 0.0 || (q.y > -geometry.hole_depth && q.x < wall)
}

/// Inside the peg's solid, for a point in the peg's (ρ, z).
fn in_peg(geometry: &Geometry, q: Vector2<f64>) -> bool {
    let r = geometry.peg_diameter / 2.0;
    let cp = geometry.peg_chamfer;
    let radius_here = if q.y < cp { r - cp + q.y } else { r };
    q.y >= 0.0 && q.y <= geometry.peg_length && q.x <= radius_here
}

/// Which body a profile bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solid {
    /// The hole's material (world frame).
    Hole,
    /// The peg (peg frame).
    Peg,
}

/// [`expansion`]'s signed distance alone, without the gradient (what
/// the contact searches compare), for `profile` bounding `solid`, with the region of
/// the boundary it is measured to.
#[inline(always)]
pub fn signed_distance(
    geometry: &Geometry,
    solid: Solid,
    profile: &Profile,
    p: &Vector3<f64>,
) -> (f64, Region) {
    let q = profile_point(p);
    let inside = match solid {
        Solid::Hole => !in_hole_air(geometry, q),
        Solid::Peg => in_peg(geometry, q),
    };
    profile.signed_distance(q, inside)
}

/// The signed distance to `solid` (negative inside; bounded by `profile`) near the
/// point `p` of its frame, to second order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expansion {
    /// The signed distance, m.
    pub value: f64,
    /// Its gradient in 3-D, pointing out of the solid (unit, but inside a corner: see
    /// [`CORNER_ROUNDING`]).
    pub gradient: Vector3<f64>,
    /// Its gradient and Hessian in (ρ, z), where the 3-D Hessian is the Hessian in
    /// the (radial, z) plane plus `∂ρ/ρ` around the axis.
    pub gradient_2d: Vector2<f64>,
    pub hessian_2d: Matrix2<f64>,
    /// The point's distance from the axis, and the unit radial direction there.
    pub rho: f64,
    pub radial: Vector3<f64>,
}

/// [`Expansion`] of the signed distance to `solid` at `p`: the nearest face's
/// distance, or inside a corner the smooth minimum of the two faces' (whose Hessian
/// has the term `−(∇a − ∇b)(∇a − ∇b)ᵀ/(2ε)` within [`CORNER_ROUNDING`] of the ridge).
pub fn expansion(
    geometry: &Geometry,
    solid: Solid,
    profile: &Profile,
    p: &Vector3<f64>,
) -> Expansion {
    let (q, radial) = to_profile_coords(p);
    let inside = match solid {
        Solid::Hole => !in_hole_air(geometry, q),
        Solid::Peg => in_peg(geometry, q),
    };
    let (best, second) = profile.two_nearest(q);
    let (distance, gradient, hessian) = if inside && in_corner_zone(best, second) {
        let (da, ga, ha) = profile.distance_expansion(q, best);
        let (db, gb, hb) = profile.distance_expansion(q, second);
        let (d, w) = smooth_min(da, db);
        let mut h = ha * w + hb * (1.0 - w);
        if (da - db).abs() < CORNER_ROUNDING {
            let dg = ga - gb;
            h -= dg * dg.transpose() / (2.0 * CORNER_ROUNDING);
        }
        (d, ga * w + gb * (1.0 - w), h)
    } else {
        profile.distance_expansion(q, best)
    };
    let sign = if inside { -1.0 } else { 1.0 };
    let gradient_2d = gradient * sign;
    Expansion {
        value: distance * sign,
        gradient: from_profile_direction(&gradient_2d, &radial),
        gradient_2d,
        hessian_2d: hessian * sign,
        rho: q.x,
        radial,
    }
}
