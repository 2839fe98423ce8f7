//! A log → the raw demonstration the learning chain processes.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use shared::link::Reading;

use super::{Log, Record};
use crate::learn::align::{AlignError, ClockMap};
use crate::learn::kinematics::Pose;
use crate::learn::pipeline::RawDemonstration;

/// Why a log does not give a raw demonstration.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// Samples carry strain-gauge counts; converting them needs the sensor's
    /// calibration, which the log format does not carry yet.
    #[error("sample {seq} holds raw gauges: the log carries no calibration to convert them")]
    Gauges {
        /// The sample's sequence number.
        seq: u32,
    },
    /// A pose whose quaternion is not finite or has no length.
    #[error("pose {index} has an invalid orientation {orientation:?}")]
    BadOrientation {
        /// Index among the log's poses.
        index: usize,
        /// The quaternion `[w, x, y, z]`.
        orientation: [f64; 4],
    },
    /// Neither sync pairs nor host receive times on both streams to fit the clocks.
    #[error("no sync pairs and no host receive times on both streams: the clocks cannot be fitted")]
    NoClockPairs,
    /// The clock fit failed.
    #[error("clock fit: {0}")]
    Clock(#[from] AlignError),
}

/// The log's streams as [`RawDemonstration`]: sample times (µs → s on the HDD clock)
/// and wrenches; poses on the motion-capture clock; the clock map of [`clock_map`].
/// Samples with a status error are left
/// out (their reading is not trusted); gaps leave holes that resampling bridges.
pub fn raw_demonstration(log: &Log) -> Result<RawDemonstration, RawError> {
    let (mut wrench_times, mut wrenches) = (Vec::new(), Vec::new());
    let (mut pose_times, mut poses) = (Vec::new(), Vec::new());
    for record in &log.records {
        match record {
            Record::Sample { sample, .. } => {
                let Reading::Wrench(w) = sample.reading else {
                    return Err(RawError::Gauges { seq: sample.seq });
                };
                if sample.status.is_error() {
                    continue;
                }
                let t = sample.time_us as f64 * 1e-6;
                wrench_times.push(t);
                wrenches.push(w.map(f64::from));
            }
            Record::Pose {
                mocap_time,
                position,
                orientation,
                ..
            } => {
                let [w, x, y, z] = *orientation;
                let q = Quaternion::new(w, x, y, z);
                if !orientation.iter().all(|c| c.is_finite()) || q.norm() < 1e-9 {
                    return Err(RawError::BadOrientation {
                        index: poses.len(),
                        orientation: *orientation,
                    });
                }
                pose_times.push(*mocap_time);
                poses.push(Pose {
                    rotation: UnitQuaternion::from_quaternion(q).to_rotation_matrix(),
                    position: Vector3::from(*position),
                });
            }
            _ => {}
        }
    }
    Ok(RawDemonstration {
        wrench_times,
        wrenches,
        pose_times,
        poses,
        clock: clock_map(log)?,
    })
}

/// Motion-capture clock → HDD clock: fitted from the sync pairs, or, when the log has
/// fewer than two, from the host receive times (each device's clock fitted to the
/// PC's, then composed).
pub fn clock_map(log: &Log) -> Result<ClockMap, RawError> {
    let mut sync = Vec::new();
    let (mut sensor_host, mut mocap_host) = (Vec::new(), Vec::new());
    let seconds = |us: u64| us as f64 * 1e-6;
    for record in &log.records {
        match record {
            Record::Sample { host_us, sample } => {
                let t = seconds(sample.time_us);
                sensor_host.extend(host_us.map(|h| (t, seconds(h))));
            }
            Record::Pose {
                host_us,
                mocap_time,
                ..
            } => mocap_host.extend(host_us.map(|h| (*mocap_time, seconds(h)))),
            Record::Sync {
                mocap_time,
                sensor_time,
            } => sync.push((*mocap_time, *sensor_time)),
            _ => {}
        }
    }
    Ok(if sync.len() >= 2 {
        ClockMap::fit(&sync)?
    } else if sensor_host.len() >= 2 && mocap_host.len() >= 2 {
        // host = a + b·mocap and host = c + d·sensor, so sensor = (a − c + b·mocap) / d.
        let mocap = ClockMap::fit(&mocap_host)?;
        let sensor = ClockMap::fit(&sensor_host)?;
        ClockMap {
            offset: (mocap.offset - sensor.offset) / sensor.rate,
            rate: mocap.rate / sensor.rate,
        }
    } else {
        return Err(RawError::NoClockPairs);
    })
}
