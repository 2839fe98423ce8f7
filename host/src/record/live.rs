//! `pegctl record`: the HDD stream and the motion-capture poses of one trial into
//! one log.
//!
//! The HDD stream is read by [`crate::hdd::read_stream`] (serial device, pty, file or
//! standard input); the poses come as CSV lines (`t,x,y,z,qw,qx,qy,qz`, columns found
//! by name) from a file, a FIFO or standard input, on a thread of their own. Both
//! append to the one [`LogWriter`] with their PC receive time. The trial ends when the
//! HDD stream ends (end of file, `--slots`, idle timeout, device failure); the pose
//! thread is waited for when its source is a regular file and otherwise left behind.
//!
//! A `.c3d` pose file holds marker positions instead: with the marker layout
//! (`--marker`) each frame is fitted to a marker-body pose ([`super::c3d`]) before the
//! HDD stream is read, and the poses are logged first, with no receive time.

use std::io::{self, BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use shared::frames::{Sensor, Tip, Transform};
use shared::link::Message;

use super::c3d::{self, C3dError, C3dPoses, MarkerLayout};
use super::{Durability, Header, LogError, LogWriter, Placement, Record};
use crate::hdd::{self, HddError, HddSource, ReadLimits, StreamReport};

/// The pose columns, in the order [`parse_pose_line`] returns them.
const POSE_COLUMNS: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];

/// Where the motion-capture poses come from.
#[derive(Clone, Debug, PartialEq)]
pub enum PoseSource {
    /// CSV lines with columns t,x,y,z,qw,qx,qy,qz (s, m) from a file or a FIFO.
    Csv(PathBuf),
    /// The same from standard input.
    Stdin,
    /// A C3D file of marker positions, each frame fitted to a marker-body pose.
    C3d {
        /// The file.
        path: PathBuf,
        /// The marker body's layout.
        layout: MarkerLayout,
        /// Frames whose rigid fit leaves a larger RMS marker residual are skipped, m.
        max_marker_rms: Option<f64>,
    },
}

impl PoseSource {
    /// A pose path as given on the command line: `-` is standard input, a name ending
    /// `.c3d` (any case) a C3D file with this layout; a layout for a CSV is refused.
    pub fn from_path(
        path: PathBuf,
        layout: Option<MarkerLayout>,
        max_marker_rms: Option<f64>,
    ) -> Result<Self, RecordError> {
        let is_c3d = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("c3d"));
        match (is_c3d, layout) {
            (true, Some(layout)) => {
                if let Some(limit) = max_marker_rms
                    && !(limit.is_finite() && limit > 0.0)
                {
                    return Err(RecordError::MarkerRms(limit));
                }
                Ok(Self::C3d {
                    path,
                    layout,
                    max_marker_rms,
                })
            }
            (true, None) => Err(RecordError::C3d(C3dError::Layout(
                "a C3D pose file needs the marker layout (--marker)".into(),
            ))),
            (false, None) if max_marker_rms.is_none() => Ok(if path.as_os_str() == "-" {
                Self::Stdin
            } else {
                Self::Csv(path)
            }),
            (false, _) => Err(RecordError::LayoutForCsv),
        }
    }
}

/// One trial to record.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    /// The HDD stream.
    pub hdd: HddSource,
    /// Stop after this many slots.
    pub slots: Option<u64>,
    /// The motion-capture poses.
    pub poses: PoseSource,
    /// Sync events seen by both clocks: CSV with columns mocap_time,sensor_time (s).
    /// Without it the clocks are fitted from the PC receive times.
    pub sync: Option<PathBuf>,
    /// The trial's name; the log is `<dir>/<trial>.log`.
    pub trial: String,
    /// Folder for the logs.
    pub dir: PathBuf,
    /// Peg tip below the sensor origin along its z axis, m (the HDD's calibration).
    pub tip_below_sensor: f32,
    /// Pose of the tip in the marker body (the calibration).
    pub marker_to_tip: Placement,
    /// Free text stored in the header.
    pub provenance: String,
}

/// Why a trial could not be recorded (what was written before stays in the log).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Both streams were asked of standard input.
    #[error("the HDD stream and the poses cannot both be standard input")]
    BothStdin,
    /// The trial name is not a plain file name.
    #[error("trial name {0:?}: use a plain file name")]
    TrialName(String),
    /// The pose file does not exist.
    #[error("{}: no such pose stream", .0.display())]
    NoPoseStream(PathBuf),
    /// A marker layout or residual limit given for a CSV pose stream.
    #[error("--marker and --max-marker-rms are for C3D pose files (*.c3d)")]
    LayoutForCsv,
    /// The residual limit is not a positive length.
    #[error("--max-marker-rms {0}: give a positive length (m)")]
    MarkerRms(f64),
    /// Poses from a file and no sync events: nothing ties the two clocks together.
    #[error(
        "{}: a pose file is read all at once, so when its poses arrive says nothing of when they were taken: give --sync (events both clocks saw), or stream the poses live (a FIFO or -)",
        .0.display()
    )]
    NoClock(PathBuf),
    /// The sync file is unreadable or malformed.
    #[error("{}: {reason}", path.display())]
    Sync {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The C3D file or its layout.
    #[error(transparent)]
    C3d(#[from] C3dError),
    /// The log folder could not be made.
    #[error("{}: {source}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// Writing the log failed.
    #[error("{}: {source}", path.display())]
    Log {
        /// The log.
        path: PathBuf,
        /// Why.
        source: LogError,
    },
    /// The HDD stream could not be opened or read.
    #[error(transparent)]
    Hdd(#[from] HddError),
    /// The log was already closed (a fault of this program).
    #[error("the log was closed twice")]
    Closed,
}

/// What a recorded trial holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// The log.
    pub path: PathBuf,
    /// Records written.
    pub records: u64,
    /// What the HDD reader counted.
    pub report: StreamReport,
    /// Poses logged.
    pub poses: u64,
    /// Pose lines (or C3D frames) rejected, each kept in the log.
    pub rejected_lines: u64,
    /// The C3D fit's summary, for a C3D pose file.
    pub c3d_summary: Option<String>,
}

impl Recorded {
    /// Whether the HDD reader lost or rejected anything, the device failed, pose lines
    /// were rejected (all of it is in the log), or no pose arrived.
    pub fn has_faults(&self) -> bool {
        self.report.has_faults() || self.rejected_lines > 0 || self.poses == 0
    }
}

/// What is wrong with a pose CSV.
#[derive(Debug, thiserror::Error)]
pub enum PoseCsvError {
    /// The header line lacks a column.
    #[error("pose CSV: no column {0:?} in the header line")]
    MissingColumn(&'static str),
    /// A line has too few fields.
    #[error("{found} fields, the header has {needed}")]
    TooFewFields {
        /// Fields found.
        found: usize,
        /// Fields needed.
        needed: usize,
    },
    /// A field is not a finite number.
    #[error("field {column:?} is not a finite number: {text:?}")]
    NotANumber {
        /// The column.
        column: &'static str,
        /// The text.
        text: String,
    },
}

/// Where each pose column sits in a CSV header line.
pub fn pose_columns(header: &str) -> Result<[usize; 8], PoseCsvError> {
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut at = [0; 8];
    for (slot, column) in at.iter_mut().zip(POSE_COLUMNS) {
        *slot = names
            .iter()
            .position(|n| *n == column)
            .ok_or(PoseCsvError::MissingColumn(column))?;
    }
    Ok(at)
}

/// One pose line → `[t, x, y, z, qw, qx, qy, qz]`.
pub fn parse_pose_line(line: &str, columns: &[usize; 8]) -> Result<[f64; 8], PoseCsvError> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    let needed = columns.iter().max().map_or(0, |m| m + 1);
    if fields.len() < needed {
        return Err(PoseCsvError::TooFewFields {
            found: fields.len(),
            needed,
        });
    }
    let mut out = [0.0; 8];
    for ((value, &i), column) in out.iter_mut().zip(columns).zip(POSE_COLUMNS) {
        let text = fields[i];
        *value = text
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| PoseCsvError::NotANumber {
                column,
                text: text.to_string(),
            })?;
    }
    Ok(out)
}

fn now_us() -> Option<u64> {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .ok()
        .map(|d| d.as_micros() as u64)
}

/// The writer both streams share; `None` once the trial is closed. A write error is
/// kept (the first one) and ends the recording with that error.
struct Shared {
    writer: Option<LogWriter>,
    error: Option<LogError>,
    poses: u64,
    rejected_lines: u64,
}

impl Shared {
    fn append(&mut self, record: Record) {
        let Some(writer) = &mut self.writer else {
            return; // the trial is over: what arrives later belongs to no trial
        };
        if self.error.is_some() {
            return;
        }
        match record {
            Record::Pose { .. } => self.poses += 1,
            Record::RejectedPoseLine { .. } => self.rejected_lines += 1,
            _ => {}
        }
        if let Err(e) = writer.append(record) {
            self.error = Some(e);
        }
    }
}

fn lock(shared: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Appends every line of a pose stream; a line that is not UTF-8 or does not parse is
/// kept as a rejected line.
fn record_poses(source: Box<dyn io::Read + Send>, shared: &Mutex<Shared>) {
    let mut lines = BufReader::new(source).split(b'\n');
    let columns = match lines.next() {
        Some(Ok(header)) => pose_columns(&String::from_utf8_lossy(&header)),
        _ => return,
    };
    let columns = match columns {
        Ok(c) => c,
        Err(e) => {
            eprintln!("pegctl record: {e}; no poses recorded");
            return;
        }
    };
    for (number, line) in (2u64..).zip(lines) {
        let line = match line {
            Ok(line) => line,
            Err(e) => {
                eprintln!("pegctl record: pose stream: {e}; no further poses");
                break;
            }
        };
        let host_us = now_us();
        let parsed = std::str::from_utf8(&line)
            .map_err(|_| "not UTF-8".to_string())
            .and_then(|l| parse_pose_line(l, &columns).map_err(|e| e.to_string()));
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let record = match parsed {
            Ok([t, x, y, z, qw, qx, qy, qz]) => Record::Pose {
                host_us,
                mocap_time: t,
                position: [x, y, z],
                orientation: [qw, qx, qy, qz],
            },
            Err(reason) => Record::RejectedPoseLine {
                line: number,
                text: String::from_utf8_lossy(&line).into_owned(),
                reason,
            },
        };
        lock(shared).append(record);
    }
}

/// Sync pairs from a CSV with columns mocap_time,sensor_time.
fn read_sync(path: &Path) -> Result<Vec<Record>, RecordError> {
    let bad = |reason: String| RecordError::Sync {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| bad(format!("no column {name:?}")))
    };
    let (m, s) = (column("mocap_time")?, column("sensor_time")?);
    let mut out = Vec::new();
    for (number, line) in (2..).zip(lines).filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let number_at = |i: usize| {
            fields
                .get(i)
                .and_then(|f| f.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("line {number}: not a number")))
        };
        out.push(Record::Sync {
            mocap_time: number_at(m)?,
            sensor_time: number_at(s)?,
        });
    }
    Ok(out)
}

fn open_source(path: &Path) -> io::Result<Box<dyn io::Read + Send>> {
    Ok(if path.as_os_str() == "-" {
        Box::new(io::stdin())
    } else {
        Box::new(std::fs::File::open(path)?)
    })
}

/// Refuses options that cannot make a trial, before anything is written.
fn check(options: &RecordOptions) -> Result<(), RecordError> {
    if options.poses == PoseSource::Stdin && options.hdd.is_stdin() {
        return Err(RecordError::BothStdin);
    }
    // The trial names a file in the folder, nothing else.
    let trial = &options.trial;
    if trial.is_empty() || trial.contains(['/', '\\']) || trial.starts_with('.') {
        return Err(RecordError::TrialName(trial.clone()));
    }
    if let PoseSource::Csv(path) | PoseSource::C3d { path, .. } = &options.poses
        && !path.exists()
    {
        return Err(RecordError::NoPoseStream(path.clone()));
    }
    // A file's poses arrive all at once: their receive times cannot fit the clocks.
    if options.sync.is_none()
        && let PoseSource::Csv(path) | PoseSource::C3d { path, .. } = &options.poses
        && path.is_file()
    {
        return Err(RecordError::NoClock(path.clone()));
    }
    Ok(())
}

/// Creates the log with its header and the sync pairs.
fn create_log(
    options: &RecordOptions,
    path: &Path,
    sync: Vec<Record>,
) -> Result<LogWriter, LogError> {
    let sensor_to_tip = Transform::<Sensor, Tip>::along_z(-options.tip_below_sensor);
    let header = Header::new(
        options.trial.clone(),
        Placement::from(&sensor_to_tip),
        options.marker_to_tip,
        options.provenance.clone(),
    );
    let mut writer = LogWriter::create(path, &header, Durability::Live)?;
    for record in sync {
        writer.append(record)?;
    }
    Ok(writer)
}

/// Appends fitted C3D poses (not received live: no receive times); a skipped frame
/// is kept as a rejected line whose number is the C3D frame number.
fn append_c3d(writer: &mut LogWriter, c3d: &C3dPoses) -> Result<(), LogError> {
    for fitted in &c3d.poses {
        let [t, x, y, z, qw, qx, qy, qz] = fitted.pose;
        writer.append(Record::Pose {
            host_us: None,
            mocap_time: t,
            position: [x, y, z],
            orientation: [qw, qx, qy, qz],
        })?;
    }
    for (frame, reason) in &c3d.skipped {
        writer.append(Record::RejectedPoseLine {
            line: u64::from(*frame),
            text: format!("C3D frame {frame}"),
            reason: reason.to_string(),
        })?;
    }
    Ok(())
}

/// The pose thread for a live pose stream (opened on it: opening a FIFO waits for
/// its writer).
fn spawn_pose_reader(
    poses: &PoseSource,
    shared: &Arc<Mutex<Shared>>,
) -> Option<std::thread::JoinHandle<()>> {
    let source = match poses {
        PoseSource::C3d { .. } => return None,
        PoseSource::Stdin => PathBuf::from("-"),
        PoseSource::Csv(path) => path.clone(),
    };
    let shared = Arc::clone(shared);
    Some(std::thread::spawn(move || match open_source(&source) {
        Ok(stream) => record_poses(stream, &shared),
        Err(e) => eprintln!(
            "pegctl record: {}: {e}; no poses recorded",
            source.display()
        ),
    }))
}

/// Records one trial: the HDD stream and the poses into `<dir>/<trial>.log`, ending
/// when the HDD stream ends (end of file, the slot limit, idle timeout, device
/// failure). `observe` sees every HDD message as it arrives.
pub fn record(
    options: &RecordOptions,
    mut observe: impl FnMut(&Message),
) -> Result<Recorded, RecordError> {
    check(options)?;
    let sync = options.sync.as_deref().map(read_sync).transpose()?;
    // A C3D file is read and fitted before anything is written: a bad one leaves no log.
    let c3d_poses = match &options.poses {
        PoseSource::C3d {
            path,
            layout,
            max_marker_rms,
        } => Some(c3d::read_c3d(path, layout, *max_marker_rms)?),
        _ => None,
    };
    std::fs::create_dir_all(&options.dir).map_err(|source| RecordError::Folder {
        path: options.dir.clone(),
        source,
    })?;
    let path = options.dir.join(format!("{}.log", options.trial));
    let log_error = |source| RecordError::Log {
        path: path.clone(),
        source,
    };
    let mut writer = create_log(options, &path, sync.unwrap_or_default()).map_err(log_error)?;
    if let Some(c3d) = &c3d_poses {
        append_c3d(&mut writer, c3d).map_err(log_error)?;
    }
    let shared = Arc::new(Mutex::new(Shared {
        writer: Some(writer),
        error: None,
        poses: c3d_poses.as_ref().map_or(0, |c| c.poses.len() as u64),
        rejected_lines: c3d_poses.as_ref().map_or(0, |c| c.skipped.len() as u64),
    }));
    let poses_are_finite = matches!(&options.poses, PoseSource::Csv(p) if p.is_file());
    let pose_thread = spawn_pose_reader(&options.poses, &shared);

    let limits = ReadLimits {
        slots: options.slots,
    };
    let on_message = |m: &Message| {
        let host_us = now_us();
        observe(m);
        let record = match *m {
            Message::Sample(sample) => Record::Sample { host_us, sample },
            Message::Gap(gap) => Record::Gap { host_us, gap },
            Message::Command(_) => return, // counted as unexpected by the reader
        };
        lock(&shared).append(record);
    };
    let warn = |e: HddError| eprintln!("pegctl record: stop not sent: {e}");
    let report = hdd::read_source(&options.hdd, limits, on_message, warn)?;
    // A pose file is read to its end; a live pose stream goes on after the trial, and
    // only what arrived during it is kept.
    if poses_are_finite
        && let Some(thread) = pose_thread
        && thread.join().is_err()
    {
        eprintln!("pegctl record: the pose reader failed");
    }
    finish(&shared, path, report, c3d_poses.map(|c| c.summary()))
}

/// Closes the log with its `End` record, unless a write failed.
fn finish(
    shared: &Mutex<Shared>,
    path: PathBuf,
    report: StreamReport,
    c3d_summary: Option<String>,
) -> Result<Recorded, RecordError> {
    let mut state = lock(shared);
    let (poses, rejected_lines) = (state.poses, state.rejected_lines);
    let log_error = |source| RecordError::Log {
        path: path.clone(),
        source,
    };
    if let Some(e) = state.error.take() {
        return Err(log_error(e));
    }
    let writer = state.writer.take().ok_or(RecordError::Closed)?;
    let records = writer.records();
    writer
        .finish(format!(
            "HDD: {}poses: {poses} ({rejected_lines} lines rejected){}",
            report.summary(),
            c3d_summary
                .as_ref()
                .map(|c| format!("; {c}"))
                .unwrap_or_default()
        ))
        .map_err(log_error)?;
    Ok(Recorded {
        path,
        records,
        report,
        poses,
        rejected_lines,
        c3d_summary,
    })
}
