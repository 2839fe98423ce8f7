//! Setpoints streamed to the robot outside a trial (the retract between trials,
//! `pegctl identify`'s moves), every cycle supervised as in a trial: a usable sensor
//! sample, the tip load within the limits, the setpoint inside the workspace, no
//! SIGINT/SIGTERM. Any failure sends the Stream Motion stop and nothing more.
//!
//! ```text
//! start ─▶ status ─▶ newest sample ─▶ checks ─▶ send setpoint ─▶ next status ...
//!                                         └─▶ fail: stop packet, the reason returned
//! ```

use nalgebra::Isometry3;
use shared::frames::{Tip, Wrench};

use super::insertion::InsertionSettings;
use super::supervisor::{StopReason, Supervisor};
use super::trial::{SampleSource, drain};
use crate::stream_motion::profile::{Bounds, LinearMove};
use crate::stream_motion::{Client, Target, wire};

/// One supervised cycle: what was reported and read before the setpoint was sent.
#[derive(Clone, Copy, Debug)]
pub struct GuardedCycle {
    /// The flange pose in the status this cycle answered.
    pub reported: Isometry3<f64>,
    /// The tip wrench read this cycle (bias removed), before the setpoint was sent.
    pub wrench: Wrench<Tip>,
    /// The flange setpoint sent.
    pub sent: Isometry3<f64>,
}

/// A Stream Motion session whose every setpoint is supervised.
pub struct Guarded<'a> {
    client: &'a mut Client,
    sensor: &'a mut dyn SampleSource,
    settings: &'a InsertionSettings,
    supervisor: Supervisor,
    reported: Isometry3<f64>,
    sent: Isometry3<f64>,
}

impl<'a> Guarded<'a> {
    /// Starts a session: the robot's first status gives where the flange is.
    pub fn start(
        client: &'a mut Client,
        sensor: &'a mut dyn SampleSource,
        settings: &'a InsertionSettings,
    ) -> Result<Self, StopReason> {
        let status = client.start().map_err(StopReason::Robot)?;
        let reported = wire::pose_from_wire(&status.cartesian);
        Ok(Self {
            client,
            sensor,
            settings,
            supervisor: Supervisor::new(settings.supervisor),
            reported,
            sent: reported,
        })
    }

    /// The flange pose in the newest status.
    pub fn reported(&self) -> Isometry3<f64> {
        self.reported
    }

    /// The last setpoint sent (at the start: the reported pose), where the next move
    /// must begin: the robot reports its buffer's commands a few cycles late.
    pub fn sent(&self) -> Isometry3<f64> {
        self.sent
    }

    /// The task settings it moves with (tip transform, limits, cycle).
    pub fn settings(&self) -> &InsertionSettings {
        self.settings
    }

    /// One cycle: checks the newest sample and `setpoint`, sends it, and waits for the
    /// next status (unless `last`). On a failure the robot is stopped.
    pub fn step(
        &mut self,
        setpoint: &Isometry3<f64>,
        last: bool,
    ) -> Result<GuardedCycle, StopReason> {
        let reported = self.reported;
        let result = self.checked(setpoint).and_then(|wrench| {
            self.client
                .send(Target::Cartesian(*setpoint), last)
                .map_err(StopReason::Robot)?;
            self.sent = *setpoint;
            if !last {
                let status = self.client.next_status().map_err(StopReason::Robot)?;
                self.reported = wire::pose_from_wire(&status.cartesian);
            }
            Ok(wrench)
        });
        match result {
            Ok(wrench) => Ok(GuardedCycle {
                reported,
                wrench,
                sent: *setpoint,
            }),
            Err(reason) => {
                let _ = self.client.stop();
                Err(reason)
            }
        }
    }

    fn checked(&mut self, setpoint: &Isometry3<f64>) -> Result<Wrench<Tip>, StopReason> {
        if let Some(signal) = super::interrupt::requested() {
            return Err(StopReason::Interrupted(signal));
        }
        let w = self.supervisor.sample(&self.sensor.newest())?;
        let at_tip = self.settings.sensor_to_tip.wrench(&w);
        self.supervisor.load(&at_tip.force, &at_tip.torque)?;
        self.supervisor.setpoint(setpoint)?;
        Ok(at_tip)
    }

    /// The setpoints of a jerk-limited straight line of the flange from `from` to `to`
    /// within the settings' limits, one per cycle, ending at `to`.
    pub fn line(&self, from: &Isometry3<f64>, to: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let (s, l) = (self.settings, &self.settings.limits);
        let linear = Bounds {
            speed: f64::from(l.linear_speed),
            acceleration: f64::from(l.linear_accel),
            jerk: s.jerk.0,
        };
        let angular = Bounds {
            speed: f64::from(l.angular_speed),
            acceleration: f64::from(l.angular_accel),
            jerk: s.jerk.1,
        };
        let line = LinearMove::new(*from, *to, linear, angular);
        let cycles = (line.duration() / s.cycle).ceil().max(1.0) as usize;
        (1..=cycles).map(|k| line.at(k as f64 * s.cycle)).collect()
    }

    /// Streams `setpoints`, calling `seen` with every cycle.
    pub fn follow(
        &mut self,
        setpoints: &[Isometry3<f64>],
        mut seen: impl FnMut(&GuardedCycle),
    ) -> Result<(), StopReason> {
        for pose in setpoints {
            seen(&self.step(pose, false)?);
        }
        Ok(())
    }

    /// Ends the session with the stop packet, having sent nothing (or nothing more).
    pub fn abandon(self) {
        let _ = self.client.stop();
    }

    /// Holds `pose` as the last command and lets the robot finish its buffer; the
    /// session ends with the stop packet.
    pub fn finish(mut self, pose: &Isometry3<f64>) -> Result<(), StopReason> {
        self.step(pose, true)?;
        drain(self.client)
    }
}
