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
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use shared::frames::{Sensor, Tip, Transform};
use shared::link::{Command, Message};

use super::c3d::{self, LayoutMarker, MarkerLayout};
use super::{Durability, Header, LogError, LogWriter, Placement, Record};
use crate::hdd::{self, HddArgs, ReadLimits};
use crate::learn::kinematics::MarkerBody;

/// The pose columns, in the order [`parse_pose_line`] returns them.
const POSE_COLUMNS: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];

/// `pegctl record`: one trial from the HDD stream and a pose stream into one log.
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The HDD stream: the same options as `pegctl hdd`.
    #[command(flatten)]
    pub hdd: HddArgs,
    /// Motion-capture poses: CSV with columns t,x,y,z,qw,qx,qy,qz (s, m) (`-`: stdin),
    /// or a C3D file of marker positions (name ending `.c3d`; needs `--marker`).
    #[arg(long)]
    pub poses: PathBuf,
    /// The marker layout for C3D poses.
    #[command(flatten)]
    pub c3d: C3dArgs,
    /// Sync events seen by both clocks: CSV with columns mocap_time,sensor_time (s).
    /// Without it the clocks are fitted from the PC receive times.
    #[arg(long)]
    pub sync: Option<PathBuf>,
    /// The trial's name; the log is `<dir>/<trial>.log`.
    #[arg(long)]
    pub trial: String,
    /// Folder for the logs.
    #[arg(long, default_value = "demos")]
    pub dir: PathBuf,
    /// Peg tip below the sensor origin along its z axis, m (the HDD's calibration).
    #[arg(long)]
    pub tip_below_sensor: f32,
    /// Pose of the tip in the marker body: x,y,z (m),qw,qx,qy,qz (the calibration).
    #[arg(long, value_parser = parse_placement, allow_hyphen_values = true)]
    pub marker_to_tip: Placement,
    /// Free text stored in the header.
    #[arg(long, default_value = "recorded live by pegctl record")]
    pub provenance: String,
}

/// The marker layout for a C3D pose file.
#[derive(clap::Args, Debug, Default)]
pub struct C3dArgs {
    /// A marker of the marker body in a C3D pose file: its label and its position in
    /// the marker-body frame, NAME=x,y,z (m). Repeat for each (at least 3).
    #[arg(long = "marker", value_parser = c3d::parse_marker)]
    pub markers: Vec<LayoutMarker>,
    /// Skip C3D frames whose rigid fit leaves a larger RMS marker residual, m.
    #[arg(long)]
    pub max_marker_rms: Option<f64>,
}

/// Whether a pose path names a C3D file (by its extension, any case).
fn is_c3d(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("c3d"))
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

fn parse_placement(s: &str) -> Result<Placement, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|f| f.trim().parse::<f64>().map_err(|e| format!("{f:?}: {e}")))
        .collect::<Result<_, _>>()?;
    let [x, y, z, w, qx, qy, qz] = v[..] else {
        return Err("expected x,y,z,qw,qx,qy,qz".into());
    };
    let q = nalgebra::Quaternion::new(w, qx, qy, qz);
    if q.norm() < 1e-9 {
        return Err("the quaternion has no length".into());
    }
    let rotation = nalgebra::UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .cast::<f32>();
    let origin = nalgebra::Vector3::new(x, y, z).cast::<f32>();
    Ok(Placement::from(&Transform::<MarkerBody, Tip>::new(
        rotation, origin,
    )))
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
fn read_sync(path: &Path) -> Result<Vec<Record>, Box<dyn std::error::Error>> {
    let text = std::fs::read_to_string(path)?;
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
            .ok_or_else(|| format!("{}: no column {name:?}", path.display()))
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
                .ok_or_else(|| format!("{} line {number}: not a number", path.display()))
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

/// Runs `pegctl record`. Exit status 4 when the HDD reader lost or rejected anything,
/// the device failed, pose lines were rejected (all of it is in the log), or no pose
/// arrived.
pub fn run(args: RecordArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    if args.poses.as_os_str() == "-" && args.hdd.file.as_deref() == Some(Path::new("-")) {
        return Err("the HDD stream and the poses cannot both be standard input".into());
    }
    // The trial names a file in --dir, nothing else.
    if args.trial.is_empty() || args.trial.contains(['/', '\\']) || args.trial.starts_with('.') {
        return Err(format!("trial name {:?}: use a plain file name", args.trial).into());
    }
    if args.poses.as_os_str() != "-" && !args.poses.exists() {
        return Err(format!("{}: no such pose stream", args.poses.display()).into());
    }
    let sync = args.sync.as_deref().map(read_sync).transpose()?;
    // A C3D file is read and fitted before anything is written: a bad one leaves no log.
    let c3d_poses = if is_c3d(&args.poses) {
        let layout = MarkerLayout::new(args.c3d.markers.clone())?;
        if let Some(limit) = args.c3d.max_marker_rms
            && !(limit.is_finite() && limit > 0.0)
        {
            return Err(format!("--max-marker-rms {limit}: give a positive length (m)").into());
        }
        Some(c3d::read_c3d(
            &args.poses,
            &layout,
            args.c3d.max_marker_rms,
        )?)
    } else if !args.c3d.markers.is_empty() || args.c3d.max_marker_rms.is_some() {
        return Err("--marker and --max-marker-rms are for C3D pose files (*.c3d)".into());
    } else {
        None
    };
    std::fs::create_dir_all(&args.dir)?;
    let path = args.dir.join(format!("{}.log", args.trial));
    let sensor_to_tip = Transform::<Sensor, Tip>::along_z(-args.tip_below_sensor);
    let header = Header::new(
        args.trial.clone(),
        Placement::from(&sensor_to_tip),
        args.marker_to_tip,
        args.provenance.clone(),
    );
    let mut writer = LogWriter::create(&path, &header, Durability::Live)?;
    for record in sync.into_iter().flatten() {
        writer.append(record)?;
    }
    let (mut poses, mut rejected_lines) = (0, 0);
    if let Some(c3d) = &c3d_poses {
        // Not received live: no receive times. A skipped frame is kept as a rejected
        // line whose number is the C3D frame number.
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
        poses = c3d.poses.len() as u64;
        rejected_lines = c3d.skipped.len() as u64;
        println!("{}", c3d.summary());
    }
    let shared = Arc::new(Mutex::new(Shared {
        writer: Some(writer),
        error: None,
        poses,
        rejected_lines,
    }));
    let poses_are_finite = args.poses.is_file();
    // Opened on the pose thread: opening a FIFO waits for its writer.
    let pose_thread = c3d_poses.is_none().then(|| {
        let (shared, poses) = (Arc::clone(&shared), args.poses.clone());
        std::thread::spawn(move || match open_source(&poses) {
            Ok(source) => record_poses(source, &shared),
            Err(e) => eprintln!("pegctl record: {}: {e}; no poses recorded", poses.display()),
        })
    });

    let limits = ReadLimits {
        slots: args.hdd.slots,
    };
    let verbose = args.hdd.verbose;
    let on_message = |m: &Message| {
        let host_us = now_us();
        if verbose {
            println!("{m:?}");
        }
        let record = match *m {
            Message::Sample(sample) => Record::Sample { host_us, sample },
            Message::Gap(gap) => Record::Gap { host_us, gap },
            Message::Command(_) => return, // counted as unexpected by the reader
        };
        lock(&shared).append(record);
    };
    let report = match (&args.hdd.device, &args.hdd.file) {
        (Some(device), _) => {
            let timeout = Duration::from_millis(args.hdd.idle_timeout_ms);
            let mut port = hdd::open_device(device, args.hdd.baud, timeout)?;
            let mut commands: Vec<Command> = args
                .hdd
                .rate
                .map(|hz| Command::SetRate { hz })
                .into_iter()
                .collect();
            if args.hdd.bias {
                commands.push(Command::Bias);
            }
            if args.hdd.start {
                commands.push(Command::Start);
            }
            hdd::send_commands(&mut port, &commands)?;
            let report = hdd::read_stream(&mut port, limits, on_message);
            if args.hdd.start
                && let Err(e) = hdd::send_commands(&mut port, &[Command::Stop])
            {
                eprintln!("pegctl record: stop not sent: {e}");
            }
            report
        }
        (None, Some(file)) => hdd::read_stream(&mut open_source(file)?, limits, on_message),
        (None, None) => return Err("give --device or --file".into()),
    };
    // A pose file is read to its end; a live pose stream goes on after the trial, and
    // only what arrived during it is kept.
    if poses_are_finite
        && let Some(thread) = pose_thread
        && thread.join().is_err()
    {
        eprintln!("pegctl record: the pose reader failed");
    }

    let mut state = lock(&shared);
    let (poses, rejected_lines) = (state.poses, state.rejected_lines);
    if let Some(e) = state.error.take() {
        return Err(format!("{}: {e}", path.display()).into());
    }
    let writer = state.writer.take().ok_or("the log was closed twice")?;
    let records = writer.records();
    let c3d_summary = c3d_poses.map(|c| format!("; {}", c.summary()));
    writer.finish(format!(
        "HDD: {}poses: {poses} ({rejected_lines} lines rejected){}",
        report.summary(),
        c3d_summary.unwrap_or_default()
    ))?;
    print!("{}", report.summary());
    println!(
        "wrote {}: {records} records ({} samples, {poses} poses, {rejected_lines} pose lines rejected)",
        path.display(),
        report.samples
    );
    let failed = matches!(report.end, hdd::StreamEnd::DeviceError(_));
    Ok(
        if failed || report.rejected.total() > 0 || report.lost_slots > 0 || rejected_lines > 0 {
            ExitCode::from(4)
        } else {
            ExitCode::SUCCESS
        },
    )
}
