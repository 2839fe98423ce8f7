//! `pegctl record`: one trial (HDD stream + motion-capture poses) into one log.

use std::path::PathBuf;
use std::process::ExitCode;

use host::learn::kinematics::MarkerBody;
use host::record::c3d::{self, LayoutMarker, MarkerLayout};
use host::record::{Placement, PoseSource, RecordOptions, record};
use shared::frames::{Tip, Transform};

use super::CliResult;
use super::hdd::HddArgs;

/// `pegctl record`: one trial from the HDD stream and a pose stream into one log.
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The HDD stream: the same options as `pegctl hdd`.
    #[command(flatten)]
    hdd: HddArgs,
    /// Motion-capture poses: CSV with columns t,x,y,z,qw,qx,qy,qz (s, m) (`-`: stdin),
    /// or a C3D file of marker positions (name ending `.c3d`; needs `--marker`).
    #[arg(long)]
    poses: PathBuf,
    /// A marker of the marker body in a C3D pose file: its label and its position in
    /// the marker-body frame, NAME=x,y,z (m). Repeat for each (at least 3).
    #[arg(long = "marker", value_parser = c3d::parse_marker)]
    markers: Vec<LayoutMarker>,
    /// Skip C3D frames whose rigid fit leaves a larger RMS marker residual, m.
    #[arg(long)]
    max_marker_rms: Option<f64>,
    /// Sync events seen by both clocks: CSV with columns mocap_time,sensor_time (s).
    /// Without it the clocks are fitted from the PC receive times.
    #[arg(long)]
    sync: Option<PathBuf>,
    /// The trial's name; the log is `<dir>/<trial>.log`.
    #[arg(long)]
    trial: String,
    /// Folder for the logs.
    #[arg(long, default_value = "demos")]
    dir: PathBuf,
    /// Peg tip below the sensor origin along its z axis, m (the HDD's calibration).
    #[arg(long)]
    tip_below_sensor: f32,
    /// Pose of the tip in the marker body: x,y,z (m),qw,qx,qy,qz (the calibration).
    #[arg(long, value_parser = parse_placement, allow_hyphen_values = true)]
    marker_to_tip: Placement,
    /// Free text stored in the header.
    #[arg(long, default_value = "recorded live by pegctl record")]
    provenance: String,
}

fn parse_placement(s: &str) -> Result<Placement, String> {
    let pose = host::record::parse_pose(s)?;
    Ok(Placement::from(&Transform::<MarkerBody, Tip>::new(
        pose.rotation.to_rotation_matrix().cast::<f32>(),
        pose.translation.vector.cast::<f32>(),
    )))
}

/// Runs `pegctl record`. Exit status 4 when the HDD reader lost or rejected anything,
/// the device failed, pose lines were rejected (all of it is in the log), or no pose
/// arrived.
pub fn run(args: RecordArgs) -> CliResult {
    let layout = (!args.markers.is_empty())
        .then(|| MarkerLayout::new(args.markers.clone()))
        .transpose()?;
    let options = RecordOptions {
        hdd: args.hdd.source()?,
        slots: args.hdd.slots,
        poses: PoseSource::from_path(args.poses.clone(), layout, args.max_marker_rms)?,
        sync: args.sync.clone(),
        trial: args.trial.clone(),
        dir: args.dir.clone(),
        tip_below_sensor: args.tip_below_sensor,
        marker_to_tip: args.marker_to_tip,
        provenance: args.provenance.clone(),
    };
    let recorded = record(&options, args.hdd.observer())?;
    if let Some(summary) = &recorded.c3d_summary {
        println!("{summary}");
    }
    print!("{}", recorded.report.summary());
    println!(
        "wrote {}: {} records ({} samples, {} poses, {} pose lines rejected)",
        recorded.path.display(),
        recorded.records,
        recorded.report.samples,
        recorded.poses,
        recorded.rejected_lines
    );
    if recorded.poses == 0 {
        eprintln!("pegctl record: no pose arrived: the log cannot be learned from");
    }
    Ok(if recorded.has_faults() {
        ExitCode::from(4)
    } else {
        ExitCode::SUCCESS
    })
}
