//! C3D marker files → marker-body poses, for `pegctl record --poses FILE.c3d`.
//!
//! A C3D file holds marker positions, not body poses. The marker layout (each
//! marker's name and its position in the marker-body frame, from `--marker
//! NAME=x,y,z`) turns each frame's markers into a pose by a least-squares rigid fit
//! ([`fit_rigid`]: Kabsch/Horn, with the sign fix that keeps it a proper rotation).
//! The result is the same `[t, x, y, z, qw, qx, qy, qz]` a pose CSV line gives: the
//! marker body's origin (m) and orientation (its axes in the motion-capture frame).
//!
//! The file is parsed by `c3dio`. Its header (magic, block pointers, frame range,
//! data size against the file's length) and its parameter section (record
//! structure, data sizes, the trial's actual start and end fields) are checked first,
//! because `c3dio` indexes, allocates and subtracts with those numbers unchecked; a
//! file that still makes it panic is refused as malformed. A marker is invalid in a frame when its residual is
//! negative (the C3D convention) or a coordinate is not finite. A frame with fewer
//! than 3 valid layout markers, with its valid markers (nearly) on a line, or whose
//! fit leaves a larger RMS residual than the limit is skipped and counted, never
//! turned into a pose.

use std::cell::Cell;
use std::panic::UnwindSafe;
use std::path::Path;
use std::sync::Once;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The fewest markers that fix a rigid pose.
pub const MIN_MARKERS: usize = 3;

/// Centred points whose second singular value is below this fraction of the first
/// lie (nearly) on a line: the rotation about it is not determined.
const COLLINEAR: f64 = 1e-3;

/// One marker of the layout: its C3D label and its position in the marker body, m.
#[derive(Clone, Debug, PartialEq)]
pub struct LayoutMarker {
    /// The label in the C3D file's `POINT:LABELS` (compared after trimming blanks).
    pub name: String,
    /// Position in the marker-body frame, m.
    pub position: [f64; 3],
}

/// `NAME=x,y,z` (m) → a layout marker (the `--marker` option).
pub fn parse_marker(s: &str) -> Result<LayoutMarker, String> {
    let (name, xyz) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=x,y,z (m)"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("{s:?}: the marker has no name"));
    }
    let v: Vec<f64> = xyz
        .split(',')
        .map(|f| {
            f.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{s:?}: {f:?} is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    let [x, y, z] = v[..] else {
        return Err(format!("{s:?}: expected NAME=x,y,z (m)"));
    };
    Ok(LayoutMarker {
        name: name.to_string(),
        position: [x, y, z],
    })
}

/// The markers on the marker body: at least 3, distinct names, not on one line.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerLayout {
    markers: Vec<LayoutMarker>,
}

impl MarkerLayout {
    /// Checks and keeps the layout.
    pub fn new(markers: Vec<LayoutMarker>) -> Result<Self, C3dError> {
        let bad = |reason: String| Err(C3dError::Layout(reason));
        if markers.len() < MIN_MARKERS {
            return bad(format!(
                "{} markers given, at least {MIN_MARKERS} are needed for a pose",
                markers.len()
            ));
        }
        for (i, m) in markers.iter().enumerate() {
            if markers[..i].iter().any(|o| o.name == m.name) {
                return bad(format!("marker {:?} is given twice", m.name));
            }
            if !m.position.iter().all(|c| c.is_finite()) {
                return bad(format!("marker {:?} has a non-finite position", m.name));
            }
        }
        let points: Vec<Vector3<f64>> = markers.iter().map(|m| m.position.into()).collect();
        if collinear(&points) {
            return bad("the markers lie on one line: they do not fix a rotation".into());
        }
        Ok(Self { markers })
    }

    /// The markers, in the order given.
    pub fn markers(&self) -> &[LayoutMarker] {
        &self.markers
    }
}

/// A rigid fit of body points to observed points: `observed ≈ rotation · body +
/// translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidFit {
    /// Columns: the body's axes in the observed frame.
    pub rotation: Rotation3<f64>,
    /// The body's origin in the observed frame.
    pub translation: Vector3<f64>,
    /// Root mean square of the fit's residual distances.
    pub rms: f64,
}

/// Why points do not give a rigid fit.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FitFault {
    /// Fewer than [`MIN_MARKERS`] point pairs.
    #[error("{0} valid markers, {MIN_MARKERS} needed")]
    TooFew(usize),
    /// The two lists differ in length.
    #[error("{body} body points, {observed} observed")]
    Mismatch {
        /// Body points.
        body: usize,
        /// Observed points.
        observed: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("a coordinate is not finite")]
    NotFinite,
    /// The points lie (nearly) on a line, so the rotation about it is free.
    #[error("the valid markers lie (nearly) on one line")]
    Collinear,
}

fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len() as f64
}

/// Whether centred points spread off their principal line by less than
/// [`COLLINEAR`] of their spread along it (also true for coincident points).
fn collinear(points: &[Vector3<f64>]) -> bool {
    let c = centroid(points);
    let scatter: Matrix3<f64> = points.iter().map(|p| (p - c) * (p - c).transpose()).sum();
    // Eigenvalues of the scatter are the squared singular values of the centred points.
    let mut e: Vec<f64> = scatter
        .symmetric_eigenvalues()
        .iter()
        .map(|v| v.max(0.0))
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    !(e[0] > 0.0 && e[1].sqrt() > COLLINEAR * e[0].sqrt())
}

/// The least-squares rigid motion taking `body` onto `observed` (Kabsch/Horn): the
/// SVD of the cross-covariance `H = Σ (b − b̄)(o − ō)ᵀ = U S Vᵀ` gives
/// `R = V diag(1, 1, d) Uᵀ` with `d = sign det(V Uᵀ)`, so `R` is a proper rotation
/// even when the best orthogonal fit would be a reflection (noisy or planar points),
/// and `t = ō − R b̄`.
pub fn fit_rigid(body: &[Vector3<f64>], observed: &[Vector3<f64>]) -> Result<RigidFit, FitFault> {
    if body.len() != observed.len() {
        return Err(FitFault::Mismatch {
            body: body.len(),
            observed: observed.len(),
        });
    }
    if body.len() < MIN_MARKERS {
        return Err(FitFault::TooFew(body.len()));
    }
    if !body
        .iter()
        .chain(observed)
        .all(|p| p.iter().all(|c| c.is_finite()))
    {
        return Err(FitFault::NotFinite);
    }
    if collinear(body) || collinear(observed) {
        return Err(FitFault::Collinear);
    }
    let (cb, co) = (centroid(body), centroid(observed));
    let h: Matrix3<f64> = body
        .iter()
        .zip(observed)
        .map(|(b, o)| (b - cb) * (o - co).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(FitFault::NotFinite);
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    // Flip the axis of the smallest singular value (nalgebra does not promise an order).
    let smallest = svd.singular_values.imin();
    let mut flip = Matrix3::identity();
    flip[(smallest, smallest)] = d;
    let r = v * flip * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = co - r * cb;
    let squared: f64 = body
        .iter()
        .zip(observed)
        .map(|(b, o)| (r * b + translation - o).norm_squared())
        .sum();
    let rms = (squared / body.len() as f64).sqrt();
    if !rms.is_finite() {
        return Err(FitFault::NotFinite);
    }
    Ok(RigidFit {
        rotation,
        translation,
        rms,
    })
}

/// Why a C3D file gives no poses.
#[derive(Debug, thiserror::Error)]
pub enum C3dError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a C3D file (no 0x50 in its second byte).
    #[error("{path}: not a C3D file (byte 2 is {found:#04x}, a C3D header has 0x50)")]
    NotC3d {
        /// The file.
        path: String,
        /// What byte 2 holds.
        found: u8,
    },
    /// The file ends before what its header says it holds.
    #[error("{path}: truncated: {what}")]
    Truncated {
        /// The file.
        path: String,
        /// What is missing.
        what: String,
    },
    /// The header or the parameters do not describe a readable file.
    #[error("{path}: malformed C3D file: {reason}")]
    Malformed {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The marker layout is unusable.
    #[error("marker layout: {0}")]
    Layout(String),
    /// A layout marker is not in the file.
    #[error("{path}: no marker {name:?} in the file; its markers are {labels:?}")]
    MissingMarker {
        /// The file.
        path: String,
        /// The layout's name.
        name: String,
        /// The file's labels.
        labels: Vec<String>,
    },
    /// A layout marker's name is the label of two or more of the file's markers.
    #[error("{path}: marker {name:?} appears {count} times in the file's labels")]
    AmbiguousMarker {
        /// The file.
        path: String,
        /// The name.
        name: String,
        /// How often.
        count: usize,
    },
    /// `POINT:UNITS` is not a length unit this reader knows.
    #[error("{path}: point units {units:?}; this reader knows mm, cm and m")]
    Units {
        /// The file.
        path: String,
        /// The units as stored.
        units: String,
    },
}

/// Why a frame gave no pose.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SkipReason {
    /// Fewer than [`MIN_MARKERS`] layout markers valid.
    #[error("{valid} of {layout} markers valid ({names}); {MIN_MARKERS} needed")]
    TooFewMarkers {
        /// Valid layout markers.
        valid: usize,
        /// Layout markers.
        layout: usize,
        /// The valid ones' names, comma-separated.
        names: String,
    },
    /// The valid markers do not give a fit.
    #[error("no rigid fit: {0}")]
    Fit(FitFault),
    /// The fit's RMS residual is over the limit (a swapped or mislabelled marker, or
    /// the wrong layout).
    #[error("fit RMS residual {rms_mm:.3} mm over the limit {limit_mm:.3} mm")]
    Residual {
        /// The residual, mm.
        rms_mm: f64,
        /// The limit, mm.
        limit_mm: f64,
    },
}

/// One frame's fitted pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FittedPose {
    /// The C3D frame number (the first frame's is in the header).
    pub frame: u32,
    /// `[t, x, y, z, qw, qx, qy, qz]` (s, m), as [`super::parse_pose_line`] gives.
    pub pose: [f64; 8],
    /// Markers the fit used.
    pub markers: usize,
    /// The fit's RMS residual, m.
    pub rms: f64,
}

/// What a C3D file gave.
#[derive(Clone, Debug, PartialEq)]
pub struct C3dPoses {
    /// One per frame that gave a pose, in frame order.
    pub poses: Vec<FittedPose>,
    /// The frames that did not, with why.
    pub skipped: Vec<(u32, SkipReason)>,
    /// Frames in the file.
    pub frames: usize,
    /// `POINT:RATE`, Hz.
    pub rate: f64,
    /// The first frame's number (1 for a capture's first frame).
    pub first_frame: u32,
    /// The point units as stored (`mm`, `cm` or `m`).
    pub units: String,
}

impl C3dPoses {
    /// One line: frames, poses, skips and the worst fit.
    pub fn summary(&self) -> String {
        let worst = self.poses.iter().map(|p| p.rms).fold(0.0, f64::max);
        format!(
            "C3D: {} frames at {} Hz from frame {} ({}), {} poses, {} frames skipped, largest fit RMS residual {:.3} mm",
            self.frames,
            self.rate,
            self.first_frame,
            self.units,
            self.poses.len(),
            self.skipped.len(),
            worst * 1e3
        )
    }
}

/// Reads a C3D file and fits the layout to each frame. `max_rms` (m) skips frames
/// whose fit leaves a larger RMS residual.
pub fn read_c3d(
    path: &Path,
    layout: &MarkerLayout,
    max_rms: Option<f64>,
) -> Result<C3dPoses, C3dError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| C3dError::Io {
        path: name.clone(),
        source,
    })?;
    c3d_poses(&bytes, &name, layout, max_rms)
}

/// What the header says, after checking it against the file's length.
struct HeaderFacts {
    frames: usize,
}

/// Checks the numbers in the header that `c3dio` trusts (C3D file format, the
/// header section: word 1 = parameter block and 0x50, words 2–5 = points, analog
/// samples per frame, first and last frame, words 7–8 = scale, word 9 = data block).
fn check_header(bytes: &[u8], path: &str) -> Result<HeaderFacts, C3dError> {
    let truncated = |what: String| C3dError::Truncated {
        path: path.into(),
        what,
    };
    let malformed = |reason: String| C3dError::Malformed {
        path: path.into(),
        reason,
    };
    if bytes.len() < 512 {
        return Err(truncated(format!(
            "{} bytes, a C3D header alone is 512",
            bytes.len()
        )));
    }
    if bytes[1] != 0x50 {
        return Err(C3dError::NotC3d {
            path: path.into(),
            found: bytes[1],
        });
    }
    let parameter_block = usize::from(bytes[0]);
    if parameter_block < 2 {
        return Err(malformed(format!(
            "parameters at block {parameter_block}, after the header (block 1) expected"
        )));
    }
    if bytes.len() < 512 * parameter_block {
        return Err(truncated(format!(
            "the parameters start in block {parameter_block}, the file has {} bytes",
            bytes.len()
        )));
    }
    let processor = bytes[512 * (parameter_block - 1) + 3];
    let big_endian = match processor {
        0x54 | 0x55 => false, // Intel, DEC: little-endian integers
        0x56 => true,         // MIPS
        other => {
            return Err(malformed(format!(
                "processor type {other:#04x}, expected 0x54, 0x55 or 0x56"
            )));
        }
    };
    let word = |i: usize| {
        let b = [bytes[2 * i], bytes[2 * i + 1]];
        if big_endian {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let (points, analog, first, last) = (word(1), word(2), word(3), word(4));
    let data_block = usize::from(word(8));
    if data_block <= parameter_block {
        return Err(malformed(format!(
            "data at block {data_block}, not after the parameters (block {parameter_block})"
        )));
    }
    if bytes.len() < 512 * (data_block - 1) {
        return Err(truncated(format!(
            "the data start in block {data_block}, the file has {} bytes",
            bytes.len()
        )));
    }
    if last < first {
        return Err(malformed(format!("last frame {last} before first {first}")));
    }
    // The scale's sign says integer (> 0) or float (≤ 0) data. Where the sign bit is:
    // Intel byte 15, DEC byte 13 (its words are swapped), MIPS byte 12.
    let scale = &bytes[12..16];
    let sign_byte = match processor {
        0x54 => 3,
        0x55 => 1,
        _ => 0,
    };
    let sign = scale[sign_byte] & 0x80 != 0;
    let zero = (0..4).all(|i| scale[i] & if i == sign_byte { 0x7f } else { 0xff } == 0);
    let word_bytes = if sign || zero { 4 } else { 2 };
    let frames = usize::from(last - first) + 1;
    let per_frame = (4 * usize::from(points) + usize::from(analog)) * word_bytes;
    let have = bytes.len().saturating_sub(512 * (data_block - 1));
    if frames * per_frame > have {
        return Err(truncated(format!(
            "{frames} frames of {per_frame} bytes need {} bytes of data, the file has {have}",
            frames * per_frame
        )));
    }
    check_parameters(&bytes[512..512 * (data_block - 1)], big_endian)
        .map_err(|reason| malformed(format!("parameter section: {reason}")))?;
    Ok(HeaderFacts { frames })
}

/// Walks the parameter section as `c3dio` does (from byte 4 of the bytes between the
/// header and the data; each record: name length (i8, negative = locked), group id
/// (i8, negative = a group), name, offset to the next record (u16, from the offset
/// field), then a group's description or a parameter's type, dimensions, data and
/// description; a group id of 0 or the end of the bytes ends the list). It refuses
/// what `c3dio` would compute unchecked: a name length or group id of −128 (its
/// negation overflows), data larger than the section (a product of dimensions that
/// overflows or runs past the end), so `c3dio` never allocates from a wrapped size,
/// and `TRIAL:ACTUAL_START_FIELD`/`ACTUAL_END_FIELD` it would combine with overflow
/// (a high word above 1, or an end before the start).
fn check_parameters(section: &[u8], big_endian: bool) -> Result<(), String> {
    let int16 = |b: [u8; 2]| {
        if big_endian {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        }
    };
    let mut groups: Vec<(i8, &[u8])> = Vec::new();
    // (group id, is the end field, low word, high word)
    let mut fields: Vec<(i8, bool, u16, u16)> = Vec::new();
    let byte = |i: usize| {
        section
            .get(i)
            .copied()
            .ok_or_else(|| format!("a record runs past the end at byte {i}"))
    };
    let mut index = 4;
    while index + 1 < section.len() {
        let (name_length, group) = (byte(index)? as i8, byte(index + 1)? as i8);
        if group == 0 {
            break;
        }
        if name_length == i8::MIN || group == i8::MIN {
            return Err(format!("record at byte {index} has a length or id of -128"));
        }
        let offset_at = index + 2 + usize::from(name_length.unsigned_abs());
        let offset = usize::from(int16([byte(offset_at)?, byte(offset_at + 1)?]));
        let body = offset_at + 2;
        let name = &section[index + 2..offset_at];
        if group > 0 {
            let size = match byte(body)? as i8 {
                -1 | 1 => 1,
                2 => 2,
                4 => 4,
                other => return Err(format!("parameter at byte {index} has type {other}")),
            };
            let dimensions = usize::from(byte(body + 1)?);
            let mut count: usize = 1;
            for d in 0..dimensions {
                count = count
                    .checked_mul(usize::from(byte(body + 2 + d)?).max(1))
                    .filter(|c| *c <= section.len())
                    .ok_or_else(|| {
                        format!("parameter at byte {index} is larger than the section")
                    })?;
            }
            let data = body + 2 + dimensions;
            let end = data + count * size;
            byte(end)?; // the description's length
            let field = name.to_ascii_uppercase();
            if size == 2 && count == 2 {
                let word = |i: usize| int16([section[data + 2 * i], section[data + 2 * i + 1]]);
                match &field[..] {
                    b"ACTUAL_START_FIELD" => fields.push((group, false, word(0), word(1))),
                    b"ACTUAL_END_FIELD" => fields.push((group, true, word(0), word(1))),
                    _ => {}
                }
            }
        } else {
            byte(body)?;
            groups.push((group.saturating_abs(), name));
        }
        index = offset_at + offset;
    }
    let trial = groups
        .iter()
        .find(|(_, n)| *n == b"TRIAL")
        .map(|(id, _)| *id);
    let (mut start, mut end) = (None, None);
    for &(_, is_end, low, high) in fields.iter().filter(|f| Some(f.0) == trial) {
        let name = if is_end {
            "ACTUAL_END_FIELD"
        } else {
            "ACTUAL_START_FIELD"
        };
        if high > 1 {
            return Err(format!(
                "TRIAL:{name} has high word {high} (past frame 131,070), which c3dio cannot read"
            ));
        }
        let value = usize::from(low) + 65535 * usize::from(high);
        *(if is_end { &mut end } else { &mut start }) = Some(value);
    }
    if let (Some(start), Some(end)) = (start, end)
        && end < start
    {
        return Err(format!(
            "TRIAL:ACTUAL_END_FIELD {end} before ACTUAL_START_FIELD {start}"
        ));
    }
    Ok(())
}

thread_local! {
    /// Set while this thread runs `c3dio`: its panics are caught and reported as an
    /// error, so the panic hook stays quiet for them.
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f`, catching a panic without the panic hook's message on this thread (other
/// threads' panics are reported as before).
fn quietly<T>(f: impl FnOnce() -> T + UnwindSafe) -> std::thread::Result<T> {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    QUIET.with(|q| q.set(true));
    let result = std::panic::catch_unwind(f);
    QUIET.with(|q| q.set(false));
    result
}

fn metres_per_unit(units: &str) -> Option<f64> {
    match units {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

/// [`read_c3d`] on the file's bytes (`path` names it in errors).
pub fn c3d_poses(
    bytes: &[u8],
    path: &str,
    layout: &MarkerLayout,
    max_rms: Option<f64>,
) -> Result<C3dPoses, C3dError> {
    let facts = check_header(bytes, path)?;
    let malformed = |reason: String| C3dError::Malformed {
        path: path.into(),
        reason,
    };
    let parsed = quietly(|| {
        c3dio::C3d::from_bytes(bytes).map_err(|e| match e {
            c3dio::C3dParseError::InsufficientBlocks(what) => C3dError::Truncated {
                path: path.into(),
                what: format!("the {what} section is incomplete"),
            },
            other => malformed(format!("{other:?}")),
        })
    });
    let c3d = parsed.map_err(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        malformed(format!(
            "the C3D parser failed on its parameters or data ({what})"
        ))
    })??;
    let points = &c3d.points;
    if points.rows() < facts.frames {
        return Err(C3dError::Truncated {
            path: path.into(),
            what: format!(
                "the header says {} frames, the data holds {}",
                facts.frames,
                points.rows()
            ),
        });
    }
    let rate = f64::from(points.frame_rate);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(malformed(format!("frame rate {rate} Hz")));
    }
    let units: String = points.units.iter().collect::<String>().trim().to_string();
    let scale = metres_per_unit(&units).ok_or_else(|| C3dError::Units {
        path: path.into(),
        units: units.clone(),
    })?;
    let labels: Vec<String> = points.labels.iter().map(|l| l.trim().to_string()).collect();
    let mut columns = Vec::with_capacity(layout.markers().len());
    for marker in layout.markers() {
        let found: Vec<usize> = labels
            .iter()
            .enumerate()
            .filter(|(i, l)| **l == marker.name && *i < points.cols())
            .map(|(i, _)| i)
            .collect();
        match found[..] {
            [column] => columns.push(column),
            [] => {
                return Err(C3dError::MissingMarker {
                    path: path.into(),
                    name: marker.name.clone(),
                    labels,
                });
            }
            _ => {
                return Err(C3dError::AmbiguousMarker {
                    path: path.into(),
                    name: marker.name.clone(),
                    count: found.len(),
                });
            }
        }
    }
    let first_frame = u32::from(points.first_frame);
    let mut out = C3dPoses {
        poses: Vec::new(),
        skipped: Vec::new(),
        frames: points.rows(),
        rate,
        first_frame,
        units,
    };
    for row in 0..points.rows() {
        let frame = first_frame + row as u32;
        let (mut body, mut observed, mut names) = (Vec::new(), Vec::new(), Vec::new());
        for (marker, &column) in layout.markers().iter().zip(&columns) {
            let Some(m) = points.get(row, column) else {
                continue;
            };
            let p = Vector3::new(
                f64::from(m.point[0]),
                f64::from(m.point[1]),
                f64::from(m.point[2]),
            ) * scale;
            // A negative residual (−0 included: a zero scale times −1) marks an invalid
            // marker; so does a coordinate that is not finite.
            let valid = !m.residual.is_nan()
                && !m.residual.is_sign_negative()
                && p.iter().all(|c| c.is_finite());
            if valid {
                body.push(Vector3::from(marker.position));
                observed.push(p);
                names.push(marker.name.as_str());
            }
        }
        if body.len() < MIN_MARKERS {
            out.skipped.push((
                frame,
                SkipReason::TooFewMarkers {
                    valid: body.len(),
                    layout: columns.len(),
                    names: names.join(","),
                },
            ));
            continue;
        }
        let fit = match fit_rigid(&body, &observed) {
            Ok(fit) => fit,
            Err(fault) => {
                out.skipped.push((frame, SkipReason::Fit(fault)));
                continue;
            }
        };
        if let Some(limit) = max_rms.filter(|limit| fit.rms > *limit) {
            out.skipped.push((
                frame,
                SkipReason::Residual {
                    rms_mm: fit.rms * 1e3,
                    limit_mm: limit * 1e3,
                },
            ));
            continue;
        }
        let q = UnitQuaternion::from_rotation_matrix(&fit.rotation);
        let t = (f64::from(frame) - 1.0) / rate;
        let o = fit.translation;
        out.poses.push(FittedPose {
            frame,
            pose: [t, o.x, o.y, o.z, q.w, q.i, q.j, q.k],
            markers: body.len(),
            rms: fit.rms,
        });
    }
    Ok(out)
}
