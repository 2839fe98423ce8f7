//! A simulated human demonstrator: a person inserting the HDD's peg by hand, in the
//! contact physics, recorded the way the real rig records them.
//!
//! The person is the teacher, not the answer: their skill ([`Expert`]) and their arm
//! ([`Hand`]) are hidden from everything downstream, which sees only what the rig
//! records: the HDD's wrench samples at 1 kHz on the sensor's clock and the marker
//! body's poses at 960 Hz on the motion capture's clock (each with its own offset,
//! drift and noise), and timestamp pairs of shared sync events to fit the clock map from.
//!
//! The person is two things, as in the equilibrium-point account of reaching (Bizzi,
//! Hogan, Mussa-Ivaldi & Giszter 1992): an arm with mass, stiffness and damping about
//! an equilibrium the person moves ([`Hand`], the physics' velocity-PI drive with
//! `K_I` the stiffness and `K_P` the damping), and a skill that moves that equilibrium
//! at an *intended* velocity from what they felt a reaction delay ago and where they
//! know the peg to be ([`Expert::intended`]). The recorded velocity is the intended one
//! plus the arm's passive give under the contact force; only the recorded one is logged.
//! The HDD (the Mini45 and the peg) is gripped rigidly: its chain is the sensor's and
//! the peg's own stiffness, and the peg and hole are chamfered as the paper's.

use std::collections::VecDeque;
use std::path::Path;

use host::learn::align::AlignError;
use host::learn::kinematics::{MarkerBody, Pose};
use host::learn::pipeline::{Processing, RawDemonstration};
use host::record::{Durability, Header, LogError, LogWriter, Placement, Record};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shared::frames::{Sensor, Tip, Transform};

use crate::cell::physics::arm::VelocityPi;
use crate::cell::physics::geometry::Geometry;
use crate::cell::physics::sim::{Cell, CellConfig, Drive, JointParams};

/// The demonstrator's hidden skill: the intended tip twist as a function of the
/// contact state the person perceives. On the chamfer (the tip not yet past the
/// chamfers, which the person knows from where their hand is) they yield laterally
/// to the force, which slides the peg towards the bore; in the bore a lateral yield
/// can no longer centre the peg, so they stiffen laterally and turn with the moment
/// the two-point contact puts on the peg (which rights it) and feed on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expert {
    /// Lateral yield on the chamfer at small force, m/s per N.
    pub chamfer_gain: f64,
    /// Lateral yield in the bore, m/s per N.
    pub bore_gain: f64,
    /// Tilt yield on the chamfer, rad/s per N·m.
    pub chamfer_turn: f64,
    /// Turn with the moment in the bore (two-point contact), rad/s per N·m.
    pub bore_turn: f64,
    /// Lateral force at which the lateral yield has halved, N.
    pub stiffening_force: f64,
    /// Depth at which the person takes the peg to be in the bore (past both
    /// chamfers, 2 mm at the paper's 1 mm each), m, and the width of that judgement, m.
    pub bore_depth: (f64, f64),
    /// Free-space feed speed, m/s.
    pub feed_speed: f64,
    /// Axial resistance at which the feed stops, N (above it the person eases off).
    pub stop_force: f64,
    /// Rate at which the person straightens the peg towards the upright they sense
    /// (proprioception and sight, not the wrench), 1/s: while the peg is free, and
    /// while they feel it touch (the force above [`Expert::touch_force`]).
    pub align_rate: f64,
    /// The straightening by eye while the peg touches, 1/s.
    pub contact_align_rate: f64,
    /// The force at which the person feels the peg touch, N.
    pub touch_force: f64,
    /// How the person frees a peg that has stopped going in.
    pub recovery: Recovery,
}

/// What a person does when the peg stops going in while they push (wedged or
/// straddling the entrance): they lift it a little, straighten it by eye and push
/// again. *Assumed*: no study gives a person's timing for this; the figures are of a
/// person's reaction and a deliberate corrective movement (a few tenths of a second).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recovery {
    /// The depth the peg must gain (m) within `window` (s) while the person pushes
    /// (axial force above `push`, N), or they take it as stuck.
    pub progress: f64,
    /// See `progress`, s.
    pub window: f64,
    /// See `progress`, N.
    pub push: f64,
    /// They lift at the free-space feed speed by `height` (m), or for `longest` (s)
    /// if it will not come, then push again.
    pub height: f64,
    /// See `height`, s.
    pub longest: f64,
}

impl Default for Recovery {
    fn default() -> Self {
        Self {
            progress: 0.1e-3,
            window: 0.5,
            push: 3.0,
            height: 0.5e-3,
            longest: 2.0,
        }
    }
}

/// The person's judgement of whether the peg is stuck, and the lift that follows.
#[derive(Clone, Debug, Default)]
struct Stuck {
    /// Since when the person has pushed without the peg gaining `progress`, s, and the
    /// depth then, m.
    since: Option<(f64, f64)>,
    /// While lifting: the depth to lift to (m) and the time to give up at (s).
    lift: Option<(f64, f64)>,
    /// How many lifts so far.
    lifts: usize,
}

impl Stuck {
    /// Whether the person lifts at time `t`, having felt axial force `push` with the
    /// peg at `depth`.
    fn lifting(&mut self, recovery: &Recovery, t: f64, depth: f64, push: f64) -> bool {
        if let Some((to, until)) = self.lift {
            if depth > to && t < until {
                return true;
            }
            self.lift = None;
        }
        match self.since {
            Some((_, from)) if depth > from + recovery.progress || push < recovery.push => {
                self.since = None
            }
            Some((at, _)) if t - at > recovery.window => {
                self.since = None;
                self.lift = Some((depth - recovery.height, t + recovery.longest));
                self.lifts += 1;
                return true;
            }
            None if push >= recovery.push => self.since = Some((t, depth)),
            _ => {}
        }
        false
    }
}

impl Default for Expert {
    /// A skill, not a measurement (no study gives a person's admittance per contact
    /// state in a peg-in-hole): *assumed*, chosen so that each state's loop with the
    /// hand is stable at the slowest reaction delay (`gain × stiffness × delay` under 1:
    /// 3 mm/s/N × 1500 N/m × 0.12 s = 0.54 laterally, 0.6 rad/s/N·m × 8 N·m/rad ×
    /// 0.12 s = 0.58 in tilt, the hand's rotational stiffness at full co-contraction).
    ///
    /// The tilt is righted mostly by feel, as the paper's premise has it (its Fig. 2: the
    /// person perceives the wrench and answers with a velocity): in contact the turn
    /// with the felt moment carries 89 % of the intended tilt rate's power (seeds 1..=50;
    /// `tools/tests/demonstrator.rs` holds it above 80 %), and straightening by eye
    /// (2 /s while the peg is free, 0.2 /s while it touches, both *assumed*) the rest.
    /// In issue 25's development the old person (0.1 and 0.2 rad/s/N·m, 2 /s by eye
    /// throughout) drew 71 % of that power from the sense the wrench does not carry.
    fn default() -> Self {
        Self {
            chamfer_gain: 3e-3,
            bore_gain: 0.3e-3,
            chamfer_turn: 0.3,
            bore_turn: 0.6,
            stiffening_force: 6.0,
            bore_depth: (2.0e-3, 0.3e-3),
            feed_speed: 8e-3,
            stop_force: 15.0,
            align_rate: 2.0,
            contact_align_rate: 0.2,
            touch_force: 0.5,
            recovery: Recovery::default(),
        }
    }
}

impl Expert {
    /// How sure the person is that the peg is in the bore at `depth` (m): 0 on the
    /// chamfer, 1 in the bore, a logistic step between.
    pub fn in_bore(&self, depth: f64) -> f64 {
        let (at, width) = self.bore_depth;
        1.0 / (1.0 + (-(depth - at) / width).exp())
    }

    /// The intended tip twist `[v_x v_y v_z ω_x ω_y]` (m/s, rad/s, tip frame) for a felt
    /// tip wrench `[F_x F_y F_z M_x M_y M_z]` at `depth`, at feed factor `speed`, with
    /// the peg's sensed tilt `tilt` (the rotation about the tip frame's x and y that
    /// would make it upright, rad).
    pub fn intended(&self, tip: &[f64; 6], depth: f64, speed: f64, tilt: [f64; 2]) -> [f64; 5] {
        let bore = self.in_bore(depth);
        let lateral = (tip[0] * tip[0] + tip[1] * tip[1]).sqrt();
        let gain = ((1.0 - bore) * self.chamfer_gain + bore * self.bore_gain)
            / (1.0 + lateral / self.stiffening_force);
        let feed = speed * self.feed_speed * (1.0 - tip[2] / self.stop_force);
        let (felt, sensed) = self.turn_parts(tip, depth, tilt);
        [
            gain * tip[0],
            gain * tip[1],
            -feed,
            felt[0] + sensed[0],
            felt[1] + sensed[1],
        ]
    }

    /// The intended tilt rate about the tip frame's x and y (rad/s) in its two parts:
    /// the turn with the felt moment, and the straightening towards the sensed upright.
    pub fn turn_parts(&self, tip: &[f64; 6], depth: f64, tilt: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        let bore = self.in_bore(depth);
        let turn = (1.0 - bore) * self.chamfer_turn + bore * self.bore_turn;
        let force = (tip[0] * tip[0] + tip[1] * tip[1] + tip[2] * tip[2]).sqrt();
        let align = if force > self.touch_force {
            self.contact_align_rate
        } else {
            self.align_rate
        };
        (
            [turn * tip[3], turn * tip[4]],
            [align * tilt[0], align * tilt[1]],
        )
    }
}

/// The person's arm at the hand, about the equilibrium they move: its mass, and a
/// stiffness and damping that rise with the force they hold against (co-contraction).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hand {
    /// Effective endpoint mass, kg: 0.45, the mean of Fortineau et al. 2023 (PLoS One,
    /// e0295640: endpoint mass "227 to 893 g"; docs/cell-parameters.md). The issue's
    /// 1–2 kg (the forearm and hand segment's mass, 1.52 kg in Selen, Franklin & Wolpert
    /// 2009) is not the endpoint's effective mass.
    pub mass: f64,
    /// Rotational inertia of the hand and the HDD about the grip, kg·m²: *assumed*
    /// (a 0.45 kg hand at a 5 cm radius of gyration with the HDD's 0.1 kg: 2e-3).
    pub inertia: f64,
    /// Lateral and axial stiffness relaxed and at full co-contraction, N/m: 300 and
    /// 1500, the range, inside the measured endpoint stiffnesses (Patel et al.
    /// 2014: 489–1353 N/m relaxed; Fortineau et al. 2023: 45–445; Takagi et al. 2020:
    /// 167–205 rising with grasp; docs/cell-parameters.md). It rises linearly with the
    /// held force, as measured stiffness does with voluntary force (Perreault 2004:
    /// "Elasticity increased nearly linearly with … voluntary force"; Franklin & Milner
    /// 2003: joint stiffness "linearly with both elbow and shoulder torque"); how fast
    /// is *assumed* (full at [`Hand::full_force`]; Takagi's grasp slope is far slower).
    pub stiffness: (f64, f64),
    /// Damping relaxed and at full co-contraction, N·s/m: 10 and 30, the range Tsuji et
    /// al. 1995 measured while grasping (Table 4: 10.84–30.02 N·s/m); it rises with the
    /// stiffness (*assumed*).
    pub damping: (f64, f64),
    /// Rotational stiffness at the grip relaxed and at full co-contraction, N·m/rad:
    /// *assumed* 2 and 8 (the wrist's, a few N·m/rad); no source found.
    pub turn_stiffness: (f64, f64),
    /// Rotational damping, N·m·s/rad: *assumed* 0.05 (a damping ratio about 0.3–0.6
    /// with the inertia and the stiffness range).
    pub turn_damping: f64,
    /// The force held at which co-contraction is full, N: *assumed* 10 N.
    pub full_force: f64,
    /// Time constant of co-contraction following the force, s: *assumed* 40 ms (muscle
    /// activation dynamics are of order tens of ms).
    pub activation_time: f64,
}

impl Default for Hand {
    fn default() -> Self {
        Self {
            mass: 0.45,
            inertia: 2e-3,
            stiffness: (300.0, 1500.0),
            damping: (10.0, 30.0),
            turn_stiffness: (2.0, 8.0),
            turn_damping: 0.05,
            full_force: 10.0,
            activation_time: 0.04,
        }
    }
}

impl Hand {
    /// Co-contraction for a held force `force` (N): 0 relaxed, 1 full.
    pub fn activation(&self, force: f64) -> f64 {
        (force / self.full_force).clamp(0.0, 1.0)
    }

    /// `(K_P, K_I)` of the physics' drive at `activation`: damping and stiffness.
    pub fn gains(&self, activation: f64) -> ((f64, f64), (f64, f64)) {
        let at = |(low, high): (f64, f64)| low + (high - low) * activation;
        (
            (at(self.damping), self.turn_damping),
            (at(self.stiffness), at(self.turn_stiffness)),
        )
    }

    /// The physics' drive for this hand, relaxed. Sampled every 0.1 ms: muscle is not
    /// a sampled controller, and this is twice the cell's substep.
    pub fn drive(&self) -> VelocityPi {
        let (kp, ki) = self.gains(0.0);
        VelocityPi {
            mass: self.mass,
            inertia: self.inertia,
            kp,
            ki,
            period: 1e-4,
        }
    }
}

/// How one person differs from one trial to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variability {
    /// Reaction delay range, s.
    pub reaction_delay: (f64, f64),
    /// Speed factor range applied to the feed.
    pub speed: (f64, f64),
    /// Tremor amplitude (position, m) and frequency (Hz).
    pub tremor: (f64, f64),
    /// Initial lateral error, radial, up to m.
    pub offset: f64,
    /// Initial tilt, about a random horizontal axis, up to rad.
    pub tilt: f64,
    /// How far off upright the person's sense of upright is, up to rad: *assumed* 0.5°
    /// (a person aligning a peg by eye and feel; no study found).
    pub tilt_sense: f64,
}

impl Default for Variability {
    /// Starts over Table I's test range (offsets up to 2 mm, tilts up to 3°), drawn
    /// radially as a person would place the peg by eye.
    fn default() -> Self {
        Self {
            reaction_delay: (0.06, 0.12),
            speed: (0.6, 1.4),
            tremor: (15e-6, 9.0),
            offset: 2.0e-3,
            tilt: 3.0f64.to_radians(),
            tilt_sense: 0.5f64.to_radians(),
        }
    }
}

/// The recording rig: two devices, two clocks, their noise, and where the markers sit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rig {
    /// Sensor clock offset (s) and drift (fraction).
    pub sensor_clock: (f64, f64),
    /// Motion-capture clock offset (s) and drift (fraction).
    pub mocap_clock: (f64, f64),
    /// Wrench noise per channel `[F_x F_y F_z M_x M_y M_z]` (N, N·m), standard
    /// deviations.
    pub wrench_noise: [f64; 6],
    /// Marker-body position noise, m.
    pub marker_noise: f64,
    /// Jitter of the sync events' timestamps, s.
    pub sync_jitter: f64,
    /// The marker body on the peg: its pose in the tip frame.
    pub marker_in_tip: Isometry3<f64>,
}

impl Default for Rig {
    fn default() -> Self {
        Self {
            sensor_clock: (3.2, 25e-6),
            mocap_clock: (-1.7, -40e-6),
            // A measured Mini45's (`crate::devices::virtual_mini45::MEASURED_GAUGE_NOISE_COUNTS` through
            // the default calibration): 28 mN on F_x, F_y, 57 mN on F_z, 1.0 mN·m.
            wrench_noise: [0.028, 0.028, 0.057, 1.0e-3, 1.0e-3, 1.0e-3],
            marker_noise: 5e-6,
            sync_jitter: 20e-6,
            marker_in_tip: Isometry3::from_parts(
                Translation3::new(0.01, 0.0, 0.15),
                UnitQuaternion::from_euler_angles(0.1, 0.0, 0.3),
            ),
        }
    }
}

impl Rig {
    /// The marker-to-tip calibration the processing is configured with.
    pub fn marker_to_tip(&self) -> Transform<MarkerBody, Tip> {
        let tip_in_marker = self.marker_in_tip.inverse();
        Transform::new(
            tip_in_marker.rotation.to_rotation_matrix().cast::<f32>(),
            tip_in_marker.translation.vector.cast::<f32>(),
        )
    }
}

/// The processing a rig like this one is configured with: its geometry (sensor to
/// tip, markers to tip) and `Processing::new`'s defaults.
pub fn processing(rig: &Rig) -> Processing {
    Processing::new(
        Transform::<Sensor, Tip>::along_z(-Geometry::default().peg_length as f32),
        rig.marker_to_tip(),
    )
}

/// The physics of a demonstration: the paper's chamfered peg and hole, the HDD gripped
/// rigidly (the Mini45 and the peg's own stiffness, [`JointParams::sensor_and_peg`]),
/// held by `hand`.
pub fn hand_config(hand: &Hand) -> CellConfig {
    let geometry = Geometry::default();
    CellConfig {
        geometry,
        joint: JointParams::sensor_and_peg(&geometry),
        drive: Drive::VelocityPi(hand.drive()),
        ..CellConfig::default()
    }
}

/// The rig's geometry as its operator configured it, which the log's header records:
/// not the rig's true clocks or noise, which no real log writer knows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigGeometry {
    /// Pose of the peg tip in the sensor frame.
    pub sensor_to_tip: Transform<Sensor, Tip>,
    /// Pose of the peg tip in the marker body.
    pub marker_to_tip: Transform<MarkerBody, Tip>,
}

impl From<&Rig> for RigGeometry {
    fn from(rig: &Rig) -> Self {
        let p = processing(rig);
        Self {
            sensor_to_tip: p.sensor_to_tip,
            marker_to_tip: p.marker_to_tip,
        }
    }
}

pub use devices::RigRecording;
use devices::{Devices, Observed};

/// The rig's devices and what they record, in a module of their own so that a
/// [`RigRecording`] is filled only by [`Devices::record`], from what a device
/// observes: the sensor's load and the marker body's pose.
mod devices {
    use host::learn::align::{AlignError, ClockMap};
    use host::learn::kinematics::Pose;
    use host::learn::pipeline::RawDemonstration;
    use nalgebra::{Isometry3, Vector3};
    use rand::rngs::StdRng;

    use super::{Rig, normal};

    /// What the rig measured in one trial, and only that: [`super::write_log`]'s whole
    /// view of a demonstration. Its fields are private to this module, so nothing but
    /// the devices can put a value in it; the person's [`super::Truth`] has no way in.
    #[derive(Clone, Debug, PartialEq)]
    pub struct RigRecording {
        wrench_times: Vec<f64>,
        wrenches: Vec<[f64; 6]>,
        pose_times: Vec<f64>,
        poses: Vec<Pose>,
        sync: Vec<(f64, f64)>,
        reached: bool,
        duration: f64,
    }

    impl RigRecording {
        /// The sensor's sample times, s (its clock).
        pub fn wrench_times(&self) -> &[f64] {
            &self.wrench_times
        }

        /// The sensor's samples `[F_x F_y F_z M_x M_y M_z]` (sensor frame, less the
        /// bias taken at rest, with the sensor's noise), N and N·m.
        pub fn wrenches(&self) -> &[[f64; 6]] {
            &self.wrenches
        }

        /// The motion capture's frame times, s (its clock).
        pub fn pose_times(&self) -> &[f64] {
            &self.pose_times
        }

        /// The motion capture's marker-body poses, with its noise.
        pub fn poses(&self) -> &[Pose] {
            &self.poses
        }

        /// The sync events' timestamp pairs `(motion capture, sensor)`.
        pub fn sync(&self) -> &[(f64, f64)] {
            &self.sync
        }

        /// Whether the peg went in, as the operator sees it.
        pub fn reached(&self) -> bool {
            self.reached
        }

        /// The trial's length, s, as the operator times it.
        pub fn duration(&self) -> f64 {
            self.duration
        }

        /// The streams as the processing takes them, the clock map fitted from the
        /// sync pairs.
        pub fn raw(&self) -> Result<RawDemonstration, AlignError> {
            Ok(RawDemonstration {
                wrench_times: self.wrench_times.clone(),
                wrenches: self.wrenches.clone(),
                pose_times: self.pose_times.clone(),
                poses: self.poses.clone(),
                clock: ClockMap::fit(&self.sync)?,
            })
        }
    }

    impl AsRef<RigRecording> for RigRecording {
        fn as_ref(&self) -> &RigRecording {
            self
        }
    }

    /// One step's recording: the sensor's sample, and how many motion-capture frames
    /// fell in the step.
    pub(super) struct Observed {
        pub(super) wrench: [f64; 6],
        pub(super) frames: usize,
    }

    /// The HDD's sensor, the motion capture and the sync source, each on its own clock.
    pub(super) struct Devices<'r> {
        rig: &'r Rig,
        bias: [f64; 6],
        next_mocap: f64,
        next_sync: f64,
        recording: RigRecording,
    }

    impl<'r> Devices<'r> {
        const MOCAP_PERIOD: f64 = 1.0 / 960.0;
        const SYNC_PERIOD: f64 = 0.1;

        /// The devices of `rig`, the sensor biased at its reading at rest `bias`.
        pub(super) fn new(rig: &'r Rig, bias: [f64; 6]) -> Self {
            Self {
                rig,
                bias,
                next_mocap: 0.0,
                next_sync: 0.0,
                recording: RigRecording {
                    wrench_times: Vec::new(),
                    wrenches: Vec::new(),
                    pose_times: Vec::new(),
                    poses: Vec::new(),
                    sync: Vec::new(),
                    reached: false,
                    duration: 0.0,
                },
            }
        }

        fn sensor_time(&self, t: f64) -> f64 {
            self.rig.sensor_clock.0 + t * (1.0 + self.rig.sensor_clock.1)
        }

        fn mocap_time(&self, t: f64) -> f64 {
            self.rig.mocap_clock.0 + t * (1.0 + self.rig.mocap_clock.1)
        }

        /// Records the 1 ms step at true time `t` (s): the motion capture's frames due
        /// of the peg at `peg`, a sync event if one is due, then the sensor's sample of
        /// its `load`. The draws from `rng` keep this order.
        pub(super) fn record(
            &mut self,
            t: f64,
            load: &[f64; 6],
            peg: &Isometry3<f64>,
            rng: &mut StdRng,
        ) -> Observed {
            let rig = self.rig;
            let mut frames = 0;
            while self.next_mocap <= t + 1e-12 {
                let marker = peg * rig.marker_in_tip;
                let noise = Vector3::new(normal(rng), normal(rng), normal(rng)) * rig.marker_noise;
                let time = self.mocap_time(self.next_mocap);
                self.recording.pose_times.push(time);
                self.recording.poses.push(Pose {
                    rotation: marker.rotation.to_rotation_matrix(),
                    position: marker.translation.vector + noise,
                });
                self.next_mocap += Self::MOCAP_PERIOD;
                frames += 1;
            }
            if t >= self.next_sync {
                let mocap = self.mocap_time(t) + normal(rng) * rig.sync_jitter;
                let sensor = self.sensor_time(t) + normal(rng) * rig.sync_jitter;
                self.recording.sync.push((mocap, sensor));
                self.next_sync += Self::SYNC_PERIOD;
            }
            let wrench: [f64; 6] =
                std::array::from_fn(|i| load[i] - self.bias[i] + normal(rng) * rig.wrench_noise[i]);
            let time = self.sensor_time(t);
            self.recording.wrench_times.push(time);
            self.recording.wrenches.push(wrench);
            Observed { wrench, frames }
        }

        /// The recording, with the operator's note of the outcome.
        pub(super) fn finish(mut self, reached: bool, duration: f64) -> RigRecording {
            self.recording.reached = reached;
            self.recording.duration = duration;
            self.recording
        }
    }
}

/// One recorded demonstration and how it went.
#[derive(Clone, Debug)]
pub struct Demonstration {
    /// What the rig measured: all that [`write_log`] is given.
    pub recording: RigRecording,
    /// The recording as the processing takes it, its clock map fitted from the sync
    /// pairs.
    pub raw: RawDemonstration,
}

impl Demonstration {
    /// The peg reached the target depth (the recording's note of it).
    pub fn reached(&self) -> bool {
        self.recording.reached()
    }

    /// Trial length, s.
    pub fn duration(&self) -> f64 {
        self.recording.duration()
    }
}

impl AsRef<RigRecording> for Demonstration {
    fn as_ref(&self) -> &RigRecording {
        &self.recording
    }
}

/// What the rig cannot record, one entry per 1 ms step (as the wrench samples) unless
/// said, kept for tests that compare the learner's estimates with the truth: never
/// written to a log, never handed to the learning chain.
#[derive(Clone, Debug, Default)]
pub struct Truth {
    /// The person's intended tip twist `[v_x v_y ω_x ω_y]` (tip frame, m/s, rad/s).
    pub intended: Vec<[f64; 4]>,
    /// The tip wrench the person reacted to (felt a reaction delay before), tip frame:
    /// the sensor's sample then, its noise included.
    pub felt: Vec<[f64; 6]>,
    /// The sensor's load less its bias, without the sensor's noise (sensor frame).
    pub load: Vec<[f64; 6]>,
    /// The marker body's pose without the motion capture's noise, one per frame it
    /// took (as the poses).
    pub marker: Vec<Pose>,
    /// The hand's lateral stiffness, N/m.
    pub stiffness: Vec<f64>,
    /// The physics' contacts pushed the peg from opposite sides (two-point contact).
    pub two_point: Vec<bool>,
    /// The tip's depth below the hole's top face, m.
    pub depth: Vec<f64>,
    /// The intended tilt rate's part with the felt moment ([`Expert::turn_parts`]),
    /// rad/s.
    pub turn_felt: Vec<[f64; 2]>,
    /// Its part towards the sensed upright, rad/s.
    pub turn_sensed: Vec<[f64; 2]>,
    /// How many times the person lifted a stuck peg.
    pub lifts: usize,
}

fn normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A point uniformly in the disc of radius `r`.
fn in_disc(rng: &mut StdRng, r: f64) -> (f64, f64) {
    let radius = r * rng.random_range(0.0f64..=1.0).sqrt();
    let angle = rng.random_range(0.0..std::f64::consts::TAU);
    (radius * angle.cos(), radius * angle.sin())
}

/// Whether two of `cell`'s contacts push the peg from opposite sides.
fn two_point(cell: &Cell) -> bool {
    let contacts = cell.contacts();
    contacts.iter().enumerate().any(|(i, a)| {
        contacts[i + 1..].iter().any(|b| {
            let (na, nb) = (a.contact.normal, b.contact.normal);
            na.x * nb.x + na.y * nb.y < -0.25 * na.xy().norm() * nb.xy().norm()
        })
    })
}

/// Runs one demonstration: from a random start above the hole until the tip is
/// `target_depth` into the bore or `max_duration` has passed.
/// Fails only if the trial is too short for two sync events to fit the clocks from.
pub fn demonstrate(
    expert: &Expert,
    variability: &Variability,
    rig: &Rig,
    target_depth: f64,
    max_duration: f64,
    seed: u64,
) -> Result<Demonstration, AlignError> {
    demonstrate_with_truth(expert, variability, rig, target_depth, max_duration, seed)
        .map(|(d, _)| d)
}

/// [`demonstrate`] with what the rig could not record ([`Truth`]), for tests.
pub fn demonstrate_with_truth(
    expert: &Expert,
    variability: &Variability,
    rig: &Rig,
    target_depth: f64,
    max_duration: f64,
    seed: u64,
) -> Result<(Demonstration, Truth), AlignError> {
    let mut rng = StdRng::seed_from_u64(seed);
    let hand = Hand::default();
    let config = hand_config(&hand);
    let length = config.geometry.peg_length;
    let v = variability;
    let delay = rng.random_range(v.reaction_delay.0..=v.reaction_delay.1);
    let speed = rng.random_range(v.speed.0..=v.speed.1);
    let tremor_phase = [
        rng.random_range(0.0..std::f64::consts::TAU),
        rng.random_range(0.0..std::f64::consts::TAU),
    ];
    let (x, y) = in_disc(&mut rng, v.offset);
    let (tilt_x, tilt_y) = in_disc(&mut rng, v.tilt);
    let tilt_bias = in_disc(&mut rng, v.tilt_sense);
    let mut activation = 0.0;
    let mut stuck = Stuck::default();
    let start_tip = Isometry3::from_parts(
        Translation3::new(x, y, 1.5e-3),
        UnitQuaternion::from_euler_angles(tilt_x, tilt_y, 0.0),
    );
    let to_sensor = Translation3::new(0.0, 0.0, length);
    let mut cell = Cell::new(config, start_tip * to_sensor);
    cell.advance(0.2); // the hand settles before the trial; bias is taken here
    let bias = cell.sensor_wrench();
    let mut devices = Devices::new(rig, bias);

    let step = 1e-3;
    let sensor_to_tip = Transform::<Sensor, Tip>::along_z(-length as f32);
    let mut felt: VecDeque<[f64; 6]> = VecDeque::new();
    let delay_steps = (delay / step).round() as usize;
    let mut truth = Truth::default();
    let mut t = 0.0f64;
    let mut reached = false;
    let tremor = v.tremor.0 * std::f64::consts::TAU * v.tremor.1;
    while t < max_duration {
        // The rig records what its devices observe: the peg's pose and the sensor's load.
        let (pose, load) = (cell.peg_pose(), cell.sensor_wrench());
        let Observed {
            wrench: measured,
            frames,
        } = devices.record(t, &load, &pose, &mut rng);
        let marker = pose * rig.marker_in_tip;
        truth.marker.extend(std::iter::repeat_n(
            Pose {
                rotation: marker.rotation.to_rotation_matrix(),
                position: marker.translation.vector,
            },
            frames,
        ));
        truth.load.push(std::array::from_fn(|i| load[i] - bias[i]));

        // The person reacts to what they felt a reaction delay ago, at the tip, and
        // knows (from where their hand is) how deep the peg is.
        felt.push_back(measured);
        let sensed = if felt.len() > delay_steps {
            felt.pop_front()
        } else {
            None
        }
        .unwrap_or([0.0; 6]);
        let tip = sensor_to_tip
            .wrench(&shared::frames::Wrench::from_array(
                sensed.map(|x| x as f32),
            ))
            .to_array()
            .map(f64::from);
        let depth = cell.insertion_depth();
        // The rotation (tip frame) that would make the peg upright, as sensed: the
        // peg's tilt less this trial's bias.
        let peg = cell.peg_pose().rotation;
        let upright = (peg.inverse()
            * UnitQuaternion::rotation_between(&(peg * Vector3::z()), &Vector3::z())
                .unwrap_or_else(UnitQuaternion::identity)
            * peg)
            .scaled_axis();
        let tilt = [upright.x - tilt_bias.0, upright.y - tilt_bias.1];
        let [vx, vy, mut vz, wx, wy] = expert.intended(&tip, depth, speed, tilt);
        let (turn_felt, turn_sensed) = expert.turn_parts(&tip, depth, tilt);
        if stuck.lifting(&expert.recovery, t, depth, tip[2]) {
            // Lifting: back up at the feed speed (the peg comes free, and the person
            // straightens it by eye as in free space).
            vz = speed * expert.feed_speed;
        }
        // Co-contraction follows the force the person holds against, felt as the rest.
        let held = (tip[0] * tip[0] + tip[1] * tip[1] + tip[2] * tip[2]).sqrt();
        activation += (hand.activation(held) - activation) * (step / hand.activation_time);
        let (kp, ki) = hand.gains(activation);
        cell.retune_arm(kp, ki);
        // Tremor on both lateral axes, each with its own phase.
        let shake = tremor_phase
            .map(|phase| (std::f64::consts::TAU * v.tremor.1 * t + phase).cos() * tremor);
        // The equilibrium moves at the intended twist, taken at the tip and carried to
        // the sensor origin the drive holds (the HDD is rigid).
        let reference = cell.arm_reference().unwrap_or(cell.mount_pose());
        let rotation = reference.rotation;
        let w_world = rotation * Vector3::new(wx, wy, 0.0);
        let v_tip_world = rotation * Vector3::new(vx + shake[0], vy + shake[1], vz);
        let tip_to_mount = rotation * Vector3::new(0.0, 0.0, length);
        cell.command_twist(
            reference,
            v_tip_world + w_world.cross(&tip_to_mount),
            w_world,
        );
        truth.intended.push([vx + shake[0], vy + shake[1], wx, wy]);
        truth.felt.push(tip);
        truth.stiffness.push(ki.0);
        truth.two_point.push(two_point(&cell));
        truth.depth.push(depth);
        truth.turn_felt.push(turn_felt);
        truth.turn_sensed.push(turn_sensed);
        cell.advance(step);
        t += step;
        if cell.insertion_depth() >= target_depth {
            reached = true;
            break;
        }
    }
    truth.lifts = stuck.lifts;
    let recording = devices.finish(reached, t);
    let raw = recording.raw()?;
    Ok((Demonstration { recording, raw }, truth))
}

/// Writes a demonstration as the rig would have logged it, through the recorder's
/// writer: each wrench as an HDD sample (consecutive sequence numbers, the sensor
/// time in whole µs, the wrench in f32, a clean status), each pose with its
/// motion-capture time and quaternion, the sync pairs; no host receive times.
///
/// It sees only a [`RigRecording`] (what the devices measured) and a [`RigGeometry`]
/// (what the operator configured); both are generic so it cannot look past them: the
/// person's [`Truth`] and the rig's true clocks and noise are out of its reach.
pub fn write_log(
    recording: &impl AsRef<RigRecording>,
    geometry: impl Into<RigGeometry>,
    seed: u64,
    path: &Path,
) -> Result<(), LogError> {
    let recording = recording.as_ref();
    let geometry = geometry.into();
    let header = Header::new(
        format!("demo-{seed}"),
        Placement::from(&geometry.sensor_to_tip),
        Placement::from(&geometry.marker_to_tip),
        format!("simulated: demonstrator seed {seed}"),
    );
    let mut log = LogWriter::create(path, &header, Durability::Batch)?;
    for &(mocap_time, sensor_time) in recording.sync() {
        log.append(Record::Sync {
            mocap_time,
            sensor_time,
        })?;
    }
    let samples = recording.wrench_times().iter().zip(recording.wrenches());
    for (seq, (t, w)) in (0u32..).zip(samples) {
        // The rig's sensor clock starts seconds after zero; a negative time would be a
        // rig model the HDD cannot produce.
        let time_us = (t * 1e6).round();
        if !(0.0..u64::MAX as f64).contains(&time_us) {
            return Err(LogError::Io(std::io::Error::other(format!(
                "sensor time {t} s is not a board time"
            ))));
        }
        log.append(Record::Sample {
            host_us: None,
            sample: shared::link::Sample {
                seq,
                time_us: time_us as u64,
                reading: shared::link::Reading::Wrench(w.map(|x| x as f32)),
                status: shared::ati::Status::default(),
            },
        })?;
    }
    for (&mocap_time, pose) in recording.pose_times().iter().zip(recording.poses()) {
        let q = UnitQuaternion::from_rotation_matrix(&pose.rotation);
        log.append(Record::Pose {
            host_us: None,
            mocap_time,
            position: pose.position.into(),
            orientation: [q.w, q.i, q.j, q.k],
        })?;
    }
    log.finish(format!(
        "simulated: {} samples, {} poses, reached {}, {:.3} s",
        recording.wrenches().len(),
        recording.poses().len(),
        recording.reached(),
        recording.duration()
    ))
}
