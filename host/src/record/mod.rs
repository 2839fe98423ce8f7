//! Demonstration logs: one file per trial holding the raw streams exactly as they
//! arrived, so processing can always be redone (docs/recording.md).
//!
//! A log is a sequence of self-delimiting frames, each
//! `COBS(postcard(body) ‖ CRC-32C(postcard(body)) as LE) ‖ 0x00` — the HDD link's
//! framing ([`shared::link`]) with no size limit. The first frame's body is the
//! [`Header`], whose first two fields (format name, version) never move, so any
//! version of the reader can say what a file is. Every later frame is an [`Entry`]:
//! a running index and one [`Record`]. Appending whole frames makes the file
//! crash-safe: a writer killed mid-trial leaves every complete frame readable, and
//! the reader resynchronises at the next `0x00` after a damaged one.

pub mod c3d;
mod export;
mod live;
mod log;
mod raw;

pub use export::{ExportError, ExportSummary, export_csv, export_mcap};
pub use live::{PoseCsvError, PoseSource, RecordError, RecordOptions, Recorded, record};
pub use live::{parse_pose_line, pose_columns};
pub use log::{Damage, Durability, FrameFault, Log, LogError, LogWriter, ReadReport};
pub use log::{parse_log, read_log};
pub use raw::{RawError, clock_map, raw_demonstration};

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use shared::frames::{Frame, Transform};
use shared::link::{Gap, Sample};

/// The format name in every header.
pub const FORMAT: &str = "pegctl demonstration log";
/// The version this code writes and reads.
pub const VERSION: u16 = 1;
/// What the numbers in a log mean.
pub const UNITS: &str = "SI (m, N, N·m); device times in µs on the HDD clock; \
    motion-capture times in s on its clock; host times in µs since the Unix epoch";

/// What a log says about itself and the rig it was recorded on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Always [`FORMAT`]; first, so every reader finds it.
    pub format: String,
    /// The format version; second, for the same reason.
    pub version: u16,
    /// The trial's name.
    pub trial: String,
    /// Pose of the peg tip in the sensor frame.
    pub sensor_to_tip: Placement,
    /// Pose of the peg tip in the marker body.
    pub marker_to_tip: Placement,
    /// What the numbers mean ([`UNITS`]).
    pub units: String,
    /// Free text: where the data came from ("simulated: demonstrator seed 7").
    pub provenance: String,
}

impl Header {
    /// A header of this version.
    pub fn new(
        trial: impl Into<String>,
        sensor_to_tip: Placement,
        marker_to_tip: Placement,
        provenance: impl Into<String>,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            trial: trial.into(),
            sensor_to_tip,
            marker_to_tip,
            units: UNITS.into(),
            provenance: provenance.into(),
        }
    }
}

/// A rigid placement as stored: the rotation's rows and the origin (m), in the f32
/// the shared transforms use, so a placement round-trips bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Rows of the rotation matrix (columns: the child's axes in the parent).
    pub rotation: [[f32; 3]; 3],
    /// The child's origin in the parent, m.
    pub origin: [f32; 3],
}

impl<A: Frame, B: Frame> From<&Transform<A, B>> for Placement {
    fn from(t: &Transform<A, B>) -> Self {
        let m = t.rotation.matrix();
        Self {
            rotation: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])),
            origin: [t.origin.x, t.origin.y, t.origin.z],
        }
    }
}

/// A pose written as on the command line, `x,y,z,qw,qx,qy,qz` (m, a quaternion of any
/// length but zero), e.g. `pegctl record --marker-to-tip`.
pub fn parse_pose(s: &str) -> Result<Isometry3<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|f| f.trim().parse::<f64>().map_err(|e| format!("{f:?}: {e}")))
        .collect::<Result<_, _>>()?;
    let [x, y, z, w, qx, qy, qz] = v[..] else {
        return Err("expected x,y,z,qw,qx,qy,qz".into());
    };
    if !v.iter().all(|c| c.is_finite()) {
        return Err("a number is not finite".into());
    }
    let q = Quaternion::new(w, qx, qy, qz);
    if q.norm() < 1e-9 {
        return Err("the quaternion has no length".into());
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

impl Placement {
    /// The shared transform (the rotation is taken as stored, not re-orthonormalised).
    pub fn transform<A: Frame, B: Frame>(&self) -> Transform<A, B> {
        let r = &self.rotation;
        let m = Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        );
        Transform::new(
            Rotation3::from_matrix_unchecked(m),
            Vector3::from(self.origin),
        )
    }
}

/// One framed record after the header, numbered so the reader can count lost ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// 0, 1, 2, … in the order written.
    pub index: u64,
    /// The record.
    pub record: Record,
}

/// Everything a log holds after its header. `host_us` is the PC's receive time
/// (µs since the Unix epoch) when recorded live, `None` when simulated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Record {
    /// An HDD sample exactly as it came off the link.
    Sample {
        /// Receive time on the PC.
        host_us: Option<u64>,
        /// The sample.
        sample: Sample,
    },
    /// An HDD gap message: slots the board reported missing.
    Gap {
        /// Receive time on the PC.
        host_us: Option<u64>,
        /// The gap.
        gap: Gap,
    },
    /// A marker-body pose in the motion-capture frame.
    Pose {
        /// Receive time on the PC.
        host_us: Option<u64>,
        /// Motion-capture timestamp, s.
        mocap_time: f64,
        /// Marker-body origin, m.
        position: [f64; 3],
        /// Orientation as a quaternion `[w, x, y, z]`, as the motion capture gave it.
        orientation: [f64; 4],
    },
    /// One event seen by both clocks, for the clock fit.
    Sync {
        /// On the motion-capture clock, s.
        mocap_time: f64,
        /// On the HDD (sensor) clock, s.
        sensor_time: f64,
    },
    /// A motion-capture line that did not parse, kept as text so nothing is lost.
    RejectedPoseLine {
        /// Line number in the pose stream (1 = the column names).
        line: u64,
        /// The line.
        text: String,
        /// Why it was rejected.
        reason: String,
    },
    /// The writer closed the trial; absent when it was killed.
    End {
        /// Records written before this one.
        records: u64,
        /// Why the trial ended and what the HDD reader counted (free text).
        summary: String,
    },
}
