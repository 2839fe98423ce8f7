//! `virtual-hdd`: the virtual HDD on a pseudo-terminal, for `pegctl hdd --device
//! <pty> --start` without a board. Paced to the wall clock unless `--fast`.
//!
//! With `--demonstration SEED` it is the HDD in the simulated person's hand: the
//! sensor is loaded by that person's demonstration and the motion capture's export of
//! the same trial (`poses.csv`, `sync.csv`) is written first, so that `pegctl record`
//! meets what it meets on a real cell.
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use nalgebra::{Isometry3, UnitQuaternion};
use tools::cell::physics::geometry::Geometry;
use tools::devices::virtual_hdd::{Pty, ServeLimits, VirtualHdd, serve};
use tools::devices::virtual_mini45::{LoadSource, Mini45Config, VirtualMini45};
use tools::experiment::demonstrator::{Expert, Rig, RigRecording, Variability};
use tools::experiment::teach;

#[derive(Parser)]
#[command(
    about = "A virtual HDD (virtual Mini45, the board's scheduler) streaming link frames on a pty"
)]
struct Args {
    /// Stop after this many slots (default: run until interrupted).
    #[arg(long)]
    slots: Option<u64>,
    /// Run on simulated time as fast as the reader drains instead of in real time.
    #[arg(long)]
    fast: bool,
    /// Corrupt one byte of every N-th frame.
    #[arg(long)]
    corrupt_every: Option<u64>,
    /// Gauge noise, standard deviation in counts.
    #[arg(long, default_value_t = 2.0)]
    noise: f64,
    /// Load the sensor with the simulated person's demonstration of this seed (the
    /// default person, to 20 mm deep or 15 s) instead of a slow press.
    #[arg(long, requires = "mocap")]
    demonstration: Option<u64>,
    /// With `--demonstration`: the folder the motion capture's export of the trial is
    /// written to (`poses.csv`: t,x,y,z,qw,qx,qy,qz of the marker body, s and m, on the
    /// motion capture's clock; `sync.csv`: mocap_time,sensor_time of the sync events).
    #[arg(long)]
    mocap: Option<PathBuf>,
    /// With `--demonstration`: where the marker body is mounted, as the calibration
    /// `pegctl record --marker-to-tip` takes: the tip's pose in the marker body,
    /// x,y,z (m),qw,qx,qy,qz (default: the simulated rig's own, tilted, mounting).
    #[arg(long, allow_hyphen_values = true)]
    marker_to_tip: Option<String>,
}

/// The marker body's pose in the tip frame from a `--marker-to-tip` calibration; the
/// markers sit on the handle, above the sensor, or the rig is refused.
fn marker_in_tip(calibration: &str) -> Result<Isometry3<f64>, String> {
    let tip_in_marker =
        host::record::parse_pose(calibration).map_err(|e| format!("--marker-to-tip: {e}"))?;
    let marker = tip_in_marker.inverse();
    let sensor_height = Geometry::default().peg_length;
    if marker.translation.z <= sensor_height {
        return Err(format!(
            "--marker-to-tip {calibration}: puts the marker body {:.3} m above the tip, not above the sensor ({sensor_height} m): the markers sit on the handle",
            marker.translation.z
        ));
    }
    Ok(marker)
}

/// A slow press along the peg: 0 to 20 N and back every 4 s.
fn slow_press(t_us: u64) -> [f64; 6] {
    let t = t_us as f64 * 1e-6;
    [
        0.0,
        0.0,
        10.0 - 10.0 * (std::f64::consts::TAU * t / 4.0).cos(),
        0.0,
        0.0,
        0.0,
    ]
}

/// The sensor's load along a recorded demonstration: its wrench interpolated at the
/// sensor's time, held at the first and last sample outside it (the person holds the
/// peg still before and after).
struct Replay {
    times_us: Vec<f64>,
    wrenches: Vec<[f64; 6]>,
}

impl LoadSource for Replay {
    fn wrench(&mut self, t_us: u64) -> [f64; 6] {
        let t = t_us as f64;
        let after = self.times_us.partition_point(|&s| s <= t);
        match (after.checked_sub(1), self.wrenches.get(after)) {
            (Some(i), Some(next)) => {
                let w = (t - self.times_us[i]) / (self.times_us[i + 1] - self.times_us[i]);
                std::array::from_fn(|c| self.wrenches[i][c] * (1.0 - w) + next[c] * w)
            }
            (None, _) => self.wrenches.first().copied().unwrap_or_default(),
            (Some(_), None) => self.wrenches.last().copied().unwrap_or_default(),
        }
    }
}

/// Runs demonstration `seed` and writes the motion capture's export of it into `dir`;
/// returns the sensor's load and the board time to start at, µs (the rig's sensor
/// clock at the first sample). The rig's sensor is noiseless here: the virtual Mini45
/// adds its own gauge noise.
fn demonstration(
    seed: u64,
    dir: &Path,
    marker_in_tip: Option<Isometry3<f64>>,
) -> Result<(Replay, u64), Box<dyn std::error::Error>> {
    let default = Rig::default();
    let rig = Rig {
        wrench_noise: [0.0; 6],
        marker_in_tip: marker_in_tip.unwrap_or(default.marker_in_tip),
        ..default
    };
    let run = teach::demonstration(&Expert::default(), &Variability::default(), &rig, seed)
        .map_err(|e| format!("demonstration {seed}: {e}"))?;
    let recording: &RigRecording = &run.recording;
    std::fs::create_dir_all(dir)?;
    let mut poses = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for (t, pose) in recording.pose_times().iter().zip(recording.poses()) {
        let q = UnitQuaternion::from_rotation_matrix(&pose.rotation);
        let p = pose.position;
        poses += &format!(
            "{t},{},{},{},{},{},{},{}\n",
            p.x, p.y, p.z, q.w, q.i, q.j, q.k
        );
    }
    std::fs::write(dir.join("poses.csv"), poses)?;
    let mut sync = String::from("mocap_time,sensor_time\n");
    for (mocap, sensor) in recording.sync() {
        sync += &format!("{mocap},{sensor}\n");
    }
    std::fs::write(dir.join("sync.csv"), sync)?;
    let times_us: Vec<f64> = recording.wrench_times().iter().map(|t| t * 1e6).collect();
    let start_us = times_us.first().copied().unwrap_or_default().max(0.0) as u64;
    eprintln!(
        "demonstration {seed}: {:.2} s, reached {}, {} samples, {} poses; motion capture export in {}",
        recording.duration(),
        recording.reached(),
        times_us.len(),
        recording.poses().len(),
        dir.display()
    );
    let replay = Replay {
        times_us,
        wrenches: recording.wrenches().to_vec(),
    };
    Ok((replay, start_us))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let config = Mini45Config {
        noise_counts: args.noise,
        ..Mini45Config::default()
    };
    let result = (|| -> Result<(), Box<dyn std::error::Error>> {
        let (load, start_us): (Box<dyn LoadSource>, u64) = match (args.demonstration, &args.mocap) {
            (Some(seed), Some(dir)) => {
                let mounting = args
                    .marker_to_tip
                    .as_deref()
                    .map(marker_in_tip)
                    .transpose()?;
                let (replay, start_us) = demonstration(seed, dir, mounting)?;
                (Box::new(replay), start_us)
            }
            _ => (Box::new(slow_press), 0),
        };
        let sensor =
            VirtualMini45::new(config, load).ok_or("the calibration matrix is singular")?;
        let pty = Pty::open()?;
        let mut hdd = VirtualHdd::new(sensor, start_us).map_err(|e| format!("session: {e}"))?;
        if let Some(k) = args.corrupt_every {
            hdd.corrupt_every(k);
        }
        eprintln!(
            "virtual HDD on {0}: pegctl hdd --device {0} --start",
            pty.slave_path.display()
        );
        let limits = ServeLimits {
            slots: args.slots,
            realtime: !args.fast,
            stop: Arc::new(AtomicBool::new(false)),
        };
        let mut master = pty.master.try_clone()?;
        serve(&mut hdd, &mut master, &limits)?;
        let (written, corrupted) = hdd.frames();
        eprintln!("{written} frames written, {corrupted} corrupted");
        Ok(())
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("virtual-hdd: {e}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The replayed load is the recording's straight-line interpolation at the
    /// sensor's time, held at both ends.
    #[test]
    fn the_replay_interpolates_the_recording_and_holds_its_ends() {
        let mut replay = Replay {
            times_us: vec![1_000.0, 2_000.0, 4_000.0],
            wrenches: vec![[0.0; 6], [10.0, -1.0, 0.0, 0.0, 0.0, 2.0], [30.0; 6]],
        };
        let at = |r: &mut Replay, t: u64| r.wrench(t);
        assert_eq!(at(&mut replay, 0), [0.0; 6]);
        assert_eq!(at(&mut replay, 1_000), [0.0; 6]);
        assert_eq!(at(&mut replay, 1_500)[0], 5.0);
        assert_eq!(at(&mut replay, 1_500)[1], -0.5);
        assert_eq!(at(&mut replay, 2_000)[5], 2.0);
        assert_eq!(at(&mut replay, 3_000)[0], 20.0);
        assert_eq!(at(&mut replay, 3_000)[1], 14.5);
        assert_eq!(at(&mut replay, 4_000), [30.0; 6]);
        assert_eq!(at(&mut replay, 9_000), [30.0; 6]);
    }
}
