//! `pegctl identify` (beyond the paper): measures on the cell what the delay-aware check
//! and its caps assume instead of taking it on trust — the axial contact stiffness the
//! feed closes against, and the delay and servo between a setpoint and the force it
//! makes — and writes them to the cell file's `[delay]` table ([`write`]).
//!
//! ```text
//! start pose ─▶ over the top face (identify.press_offset_mm, beside the hole)
//!            ─▶ down to identify.press_from_mm above the face (task.approach_mm)
//!            ─▶ slow press at identify.press_speed_mm_s until force_limit_n ─▶ stiffness
//!            ─▶ hold dwell_s ─▶ step up by step_force_n's worth ─▶ hold dwell_s ─▶ delay
//!            ─▶ back up, back to the start pose
//! ```
//! Every cycle is supervised as in a trial ([`crate::controller::guarded`]); a stop
//! at any point stops the robot and returns the reason.

pub mod fit;
pub mod write;

use nalgebra::{Isometry3, Translation3, Vector3};

use crate::controller::config::{IdentifyConfig, RunConfig};
use crate::controller::guarded::{Guarded, GuardedCycle};
use crate::controller::run::{RunError, connect};
use crate::controller::{InsertionSettings, SampleSource, StartPose, StartPoseError, StopReason};
use crate::stream_motion::Client;

/// How the experiment runs (`[identify]` of a cell file, SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentifySettings {
    /// Where the press goes, from the start pose, in the start tip's x and y, m: on the
    /// hole's top face, clear of the hole and its chamfer.
    pub press_offset: [f64; 2],
    /// The slow press starts this far above where the face should be (the task's
    /// approach below the start pose), m.
    pub press_from: f64,
    /// The press's speed, m/s.
    pub press_speed: f64,
    /// The press gives up this far below where the face should be, m.
    pub max_overtravel: f64,
    /// The press stops at this axial force, N.
    pub force_limit: f64,
    /// The step unloads about this much force, N.
    pub step_force: f64,
    /// Held before and after the step, s.
    pub dwell: f64,
}

impl IdentifySettings {
    /// A cell file's `[identify]`, in SI.
    pub fn from_config(i: &IdentifyConfig) -> Self {
        Self {
            press_offset: i.press_offset_mm.map(|x| x * 1e-3),
            press_from: i.press_from_mm * 1e-3,
            press_speed: i.press_speed_mm_s * 1e-3,
            max_overtravel: i.max_overtravel_mm * 1e-3,
            force_limit: i.force_limit_n,
            step_force: i.step_force_n,
            dwell: i.dwell_s,
        }
    }
}

/// What was measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Identified {
    /// The press.
    pub stiffness: fit::StiffnessFit,
    /// The step.
    pub delay: fit::DelayFit,
    /// The robot cycle, s.
    pub cycle: f64,
    /// The depth below the start tip where the face was met (force above a tenth of the
    /// limit), m.
    pub face_depth: f64,
}

impl Identified {
    /// The delay check's transport delay, s: from reading a sample to the servo acting
    /// on the command made from it. The check holds the command of cycle `n` (made
    /// from the sample at `nT`) over `[nT + τ_d, (n + 1)T + τ_d]`, so the setpoint sent at
    /// `nT` is reached at `(n + 1)T + τ_d`: `τ_d` is the measured command delay less one
    /// cycle. The measured delay includes the sample's age (the force is read through the
    /// sensor).
    pub fn transport_delay(&self) -> f64 {
        (self.delay.command_delay - self.cycle).max(0.0)
    }

    /// What was measured, in lines for a person.
    pub fn summary(&self) -> String {
        let (s, d) = (&self.stiffness, &self.delay);
        format!(
            "axial stiffness: {:.4e} N/m over {} points (halves {:.4e} and {:.4e}; rms {:.3} N), face met {:.3} mm below the start tip\n\
             setpoint to force: {:.1} ms and a {:.1} Hz servo, setpoints {} (rms {:.3} N, {:.4e} N/m through the step)\n\
             delay check: transport_delay_ms = {:.1} (less one {:.0} ms cycle), servo_bandwidth_hz = {:.1}, axial_stiffness_n_per_m = [{:.4e}, {:.4e}]\n",
            s.stiffness,
            s.points,
            s.range[0],
            s.range[1],
            s.rms,
            self.face_depth * 1e3,
            d.command_delay * 1e3,
            d.bandwidth_hz,
            if d.held {
                "held (a staircase)"
            } else {
                "interpolated"
            },
            d.rms,
            d.gain,
            self.transport_delay() * 1e3,
            self.cycle * 1e3,
            d.bandwidth_hz,
            s.range[0],
            s.range[1],
        )
    }
}

/// Why identification stopped.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The cell file has no `[identify]` table.
    #[error("the cell file has no [identify] table (see host/examples/cell.toml)")]
    NoSettings,
    /// The robot could not be reached or gave no limit tables.
    #[error(transparent)]
    Connect(#[from] RunError),
    /// The robot is not at the configured start pose (nothing was commanded).
    #[error(transparent)]
    StartPose(#[from] StartPoseError),
    /// A supervised cycle failed (the robot is stopped).
    #[error("stopped: {0}")]
    Stopped(#[from] StopReason),
    /// The press went `max_overtravel` past where the face should be without reaching
    /// the force limit (the robot went back to the start pose).
    #[error(
        "no face: the press went {travel_mm:.2} mm below the start tip (identify.max_overtravel_mm past task.approach_mm) and read {force:.2} N; check identify.press_offset_mm lands on the top face"
    )]
    NoFace {
        /// How far it went, mm.
        travel_mm: f64,
        /// The largest axial force it read, N.
        force: f64,
    },
    /// Contact before the slow press began.
    #[error(
        "contact {force:.2} N at {depth_mm:.2} mm below the start tip, before the slow press (identify.press_from_mm above task.approach_mm): the face is higher than the task says"
    )]
    EarlyContact {
        /// The axial force read, N.
        force: f64,
        /// Where, mm.
        depth_mm: f64,
    },
    /// A fit could not be made (the robot went back to the start pose).
    #[error(transparent)]
    Fit(#[from] fit::FitError),
}

/// What one cycle of the experiment recorded.
#[derive(Clone, Copy, Debug)]
struct Sample {
    /// Depth of the reported tip below the start tip along the start tip's axis, m.
    reported: f64,
    /// Depth of the setpoint's tip, m.
    sent: f64,
    /// Axial force, N, positive pressing.
    force: f64,
}

/// The experiment's geometry, from the start flange pose.
struct Frame {
    start: Isometry3<f64>,
    tip_in_flange: Isometry3<f64>,
    /// Down the peg's axis at the start, world.
    down: Vector3<f64>,
}

impl Frame {
    fn depth(&self, flange: &Isometry3<f64>) -> f64 {
        let tip = |f: &Isometry3<f64>| (f * self.tip_in_flange).translation.vector;
        (tip(flange) - tip(&self.start)).dot(&self.down)
    }

    fn sample(&self, c: &GuardedCycle) -> Sample {
        Sample {
            reported: self.depth(&c.reported),
            sent: self.depth(&c.sent),
            force: f64::from(c.wrench.force.z),
        }
    }

    /// `flange` moved `by` m down the axis.
    fn lowered(&self, flange: &Isometry3<f64>, by: f64) -> Isometry3<f64> {
        Translation3::from(self.down * by) * flange
    }
}

/// `pegctl identify`'s library entry point: the cell file's `[identify]` experiment
/// on its robot, with `sensor` (opened and biased by the caller, as for `pegctl run`).
pub fn run(config: &RunConfig, sensor: &mut dyn SampleSource) -> Result<Identified, IdentifyError> {
    let id = config
        .identify
        .as_ref()
        .map(IdentifySettings::from_config)
        .ok_or(IdentifyError::NoSettings)?;
    let settings = config.insertion_settings();
    let mut client = connect(config)?;
    identify(
        &mut client,
        sensor,
        &settings,
        &id,
        config.start_pose().as_ref(),
    )
}

/// Runs the experiment on `client` and `sensor` with the task's `settings` (tip,
/// limits, supervisor, approach) and returns the fits; first refuses to move when the
/// robot is not at `start_pose` (if given). The robot ends back at the start pose
/// unless a supervised cycle stopped it.
pub fn identify(
    client: &mut Client,
    sensor: &mut dyn SampleSource,
    settings: &InsertionSettings,
    id: &IdentifySettings,
    start_pose: Option<&StartPose>,
) -> Result<Identified, IdentifyError> {
    let mut g = Guarded::start(client, sensor, settings)?;
    let start = g.reported();
    if let Some(Err(e)) = start_pose.map(|p| p.check(&start)) {
        g.abandon();
        return Err(e.into());
    }
    let tip_in_flange = settings.tip_in_flange();
    let tip = start * tip_in_flange;
    let frame = Frame {
        start,
        tip_in_flange,
        down: -(tip.rotation * Vector3::z()),
    };
    let aside = tip.rotation * Vector3::new(id.press_offset[0], id.press_offset[1], 0.0);
    let over_face = Translation3::from(aside) * start;
    let fast_to = settings.approach - id.press_from;
    let press_start = frame.lowered(&over_face, fast_to);
    // A tenth of the limit is contact (well above the sensor's noise).
    let contact = id.force_limit / 10.0;

    let mut path = g.line(&start, &over_face);
    path.extend(g.line(&over_face, &press_start));
    for pose in &path {
        let s = frame.sample(&g.step(pose, false)?);
        if s.force > contact {
            back_to_start(g, &frame, &over_face)?;
            return Err(IdentifyError::EarlyContact {
                force: s.force,
                depth_mm: s.reported * 1e3,
            });
        }
    }

    // The press: down at press_speed from press_start until the force limit.
    let mut press = Vec::new();
    let per_cycle = id.press_speed * settings.cycle;
    let most = (id.press_from + id.max_overtravel) / per_cycle;
    let mut setpoint = press_start;
    let mut k = 0.0;
    loop {
        k += 1.0;
        if k > most {
            let force = press.iter().map(|s: &Sample| s.force).fold(0.0, f64::max);
            let travel_mm = frame.depth(&setpoint) * 1e3;
            back_to_start(g, &frame, &over_face)?;
            return Err(IdentifyError::NoFace { travel_mm, force });
        }
        setpoint = frame.lowered(&press_start, k * per_cycle);
        let s = frame.sample(&g.step(&setpoint, false)?);
        press.push(s);
        if s.force >= id.force_limit {
            break;
        }
    }
    let points: Vec<(f64, f64)> = press.iter().map(|s| (s.reported, s.force)).collect();
    let stiffness = fit::stiffness(&points, 2.0 * contact, 0.95 * id.force_limit);
    let face_depth = press
        .iter()
        .find(|s| s.force > contact)
        .map_or(f64::NAN, |s| s.reported);

    // The step: hold until the press's lag has settled (the fit starts from rest), a
    // few cycles more recorded, up by step_force's worth at the fitted stiffness, hold.
    let mut step = Vec::new();
    let dwell = (id.dwell / settings.cycle).ceil() as usize;
    let held = setpoint;
    if let Ok(k) = &stiffness {
        g.follow(&vec![held; dwell], |_| {})?;
        let rise = (id.step_force / k.stiffness).min(id.press_from);
        let mut poses = vec![held; 10];
        let up = frame.lowered(&held, -rise);
        poses.extend(g.line(&held, &up));
        poses.extend(vec![up; dwell]);
        g.follow(&poses, |c| step.push(frame.sample(c)))?;
    }
    back_to_start(g, &frame, &over_face)?;
    let stiffness = stiffness?;
    let commands: Vec<f64> = step.iter().map(|s| s.sent).collect();
    let forces: Vec<f64> = step.iter().map(|s| s.force).collect();
    let delay = fit::delay(settings.cycle, &commands, &forces)?;
    Ok(Identified {
        stiffness,
        delay,
        cycle: settings.cycle,
        face_depth,
    })
}

/// Up to the height over the face the experiment started from, then to the start pose.
fn back_to_start(
    mut g: Guarded<'_>,
    frame: &Frame,
    over_face: &Isometry3<f64>,
) -> Result<(), StopReason> {
    let here = g.sent();
    let up = frame.lowered(&here, -frame.depth(&here));
    let mut poses = g.line(&here, &up);
    poses.extend(g.line(&up, over_face));
    poses.extend(g.line(over_face, &frame.start));
    let (last, before) = poses
        .split_last()
        .map_or((frame.start, &[][..]), |(l, b)| (*l, b));
    g.follow(before, |_| {})?;
    g.finish(&last)
}
