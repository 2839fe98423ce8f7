//! The dynamics: a rigid peg, held at its sensor end by the robot through a 6-DoF
//! spring-damper (grasp + sensor + robot compliance), touching the hole through
//! compliant contacts with Coulomb friction. The robot is one of two drives
//! ([`Drive`]): a stiff position servo that contact forces cannot push back
//! (non-backdrivable; Stream Motion's robot), or a dynamic arm end under a Cartesian
//! velocity PI at torque level (the loop the paper's Theorem 1 models, [`super::arm`]),
//! which the chain's reaction does push.
//!
//! Integration is semi-implicit (symplectic) Euler in substeps of at most 0.1 ms:
//! velocities from forces first, then positions from the new velocities, which
//! does not gain energy on the stiff springs the way explicit Euler does.
//!
//! Friction is stick/slip with a tangential spring per contact ("anchor"): a
//! sticking contact holds its point like a stiff spring (so a wedged peg really
//! stays wedged, instead of creeping as with velocity-regularised friction); when
//! the spring force would leave the friction cone the anchor slides so that the
//! force sits on the cone. Anchors follow their contact from substep to substep
//! by edge and angle.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Matrix3, Translation3, Vector3};

use super::arm::{Arm, ArmState, VelocityPi};
use super::contact::{Contact, ContactModel, Feature, Tracker, angle_gap};
use super::geometry::Geometry;
use super::rotation::{rotation_vector, turn};

/// The peg's effective mass at its tip through rotation, `I / l²` with
/// l = 30 mm: what limits the stable stiffness and damping of a contact there.
const TIP_EFFECTIVE_MASS: f64 = 0.02;

/// The largest `dt · λmax(M⁻¹C)` of the contacts' normal damping a substep takes
/// (see `Cell::damping_split`): a quarter of semi-implicit Euler's limit of 2.
const DAMPING_BUDGET: f64 = 0.5;
/// The most pieces a substep is cut into.
const MAX_SPLIT: usize = 16;

/// Normal and tangential contact law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactParams {
    /// Normal stiffness k (N/m): Al–Al Hertz estimates give 1e6–1e7.
    pub stiffness: f64,
    /// Hunt–Crossley damping α (s/m): `F_n = k δ (1 + 1.5 α δ̇)`. Metals: 0.1–1.
    /// Larger values are not only unphysical but also, at a 30 mm lever on a
    /// 2e-5 kg·m² peg, beyond what an explicit substep of 50 µs can carry.
    pub hunt_crossley: f64,
    /// Coulomb friction coefficient μ (dry Al–Al: 0.2–1.0).
    pub friction: f64,
    /// Tangential (stick) stiffness, N/m.
    pub tangential_stiffness: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        Self {
            stiffness: 5e6,
            hunt_crossley: 1.0,
            friction: 0.3,
            tangential_stiffness: 5e6,
        }
    }
}

/// The compliance between flange and peg (grasp, sensor and robot), in the peg frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointParams {
    /// Lateral stiffness (x, y), N/m.
    pub lateral: f64,
    /// Axial stiffness (z), N/m.
    pub axial: f64,
    /// Tilt stiffness (about x, y), N·m/rad.
    pub tilt: f64,
    /// Twist stiffness (about z), N·m/rad.
    pub twist: f64,
    /// Damping ratio of each axis with the peg's mass or inertia.
    pub damping_ratio: f64,
}

impl Default for JointParams {
    fn default() -> Self {
        Self {
            lateral: 5e5,
            axial: 1e6,
            tilt: 300.0,
            twist: 300.0,
            damping_ratio: 0.7,
        }
    }
}

/// Young's modulus of the peg, Al 6061-T6: "Modulus of Elasticity 68.9 GPa"
/// (glemco.com / mfgproto.com datasheets, docs/cell-parameters.md).
pub const PEG_MODULUS: f64 = 68.9e9;
/// ATI Mini45 stiffness, lateral (Fx, Fy) and axial (Fz): "计算刚度 Kx/Ky 7.4×10⁷、
/// Kz 9.8×10⁷ N/m" (the ATI Mini45 page, quoted *secondhand* by two repository notes;
/// docs/cell-parameters.md §1). N/m.
pub const MINI45_STIFFNESS: (f64, f64) = (7.4e7, 9.8e7);
/// ATI Mini45 tilt stiffness (about x, y), N·m/rad: ≈ 2.5e4 (REFERENCE §4, marked
/// *unverified* there; docs/cell-parameters.md). Its torsion (about z) has no figure:
/// *assumed* equal to it.
pub const MINI45_TILT_STIFFNESS: f64 = 2.5e4;
/// The LR Mate 200iD's structure at the flange, lateral and axial, N/m: **no figure found**
/// (docs/cell-parameters.md §2 searched); *assumed* 1e6 and 2e6 (the survey's nominal
/// values, its range 5e5–5e6). Its wrist in tilt: no figure; *assumed* rigid, the stiff
/// (pessimistic) end, so the Mini45's tilt stiffness stands alone.
pub const ARM_STRUCTURE_STIFFNESS: (f64, f64) = (1e6, 2e6);

/// Springs in series: `1 / Σ 1/kᵢ`.
fn series(k: &[f64]) -> f64 {
    1.0 / k.iter().map(|k| 1.0 / k).sum::<f64>()
}

/// The robot arm's own structure between its motor side (what the servo or the velocity
/// PI drives) and the flange: the joints' and links' compliance, and the link-side mass
/// that moves with the flange on that compliance. Whichever loop drives the motor side,
/// the flange and the peg hang on it.
///
/// The flange–peg chain behind it (the sensor and the peg, 1.5e7 N/m and more) is
/// 300× stiffer than a small arm (3–6e4 N/m): its own mode (kHz) lies far above
/// anything the 1 kHz sensor or loop can follow, so the physics takes it as rigid (a
/// singular-perturbation reduction) and keeps its compliance in series with the arm's.
/// The link-side mass rides on the peg's body at the sensor origin; the sensor reads
/// the load on the peg's side of it (`Cell::sensor_wrench`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmStructure {
    /// Lateral stiffness at the flange (x, y), N/m; ∞ for a rigid arm.
    pub lateral: f64,
    /// Axial stiffness at the flange (z), N/m; ∞ for a rigid arm.
    pub axial: f64,
    /// Tilt stiffness at the flange (about x, y), N·m/rad; ∞ for a rigid wrist.
    pub tilt: f64,
    /// Twist stiffness at the flange (about z), N·m/rad; ∞ for a rigid wrist.
    pub twist: f64,
    /// The damping ratio of the arm's mode (the flange, link and peg on this
    /// compliance), no unit; it replaces the chain's own when the arm is not rigid.
    pub damping_ratio: f64,
    /// The link-side mass that moves with the flange, kg.
    pub link_mass: f64,
}

impl ArmStructure {
    /// No arm compliance and no link mass: the flange is where the motor side puts it.
    pub const RIGID: Self = Self {
        lateral: f64::INFINITY,
        axial: f64::INFINITY,
        tilt: f64::INFINITY,
        twist: f64::INFINITY,
        damping_ratio: 0.0,
        link_mass: 0.0,
    };

    /// The stiff chain's arm of the survey (docs/cell-parameters.md §2): 1e6 N/m lateral
    /// and 2e6 axial, *assumed* ([`ARM_STRUCTURE_STIFFNESS`]), a rigid wrist, the chain's
    /// damping ratio 0.7 and no link mass: the pessimistic `stiff` cell
    /// ([`JointParams::stiff_chain`]).
    pub const STIFF: Self = Self {
        lateral: ARM_STRUCTURE_STIFFNESS.0,
        axial: ARM_STRUCTURE_STIFFNESS.1,
        tilt: f64::INFINITY,
        twist: f64::INFINITY,
        damping_ratio: 0.7,
        link_mass: 0.0,
    };

    /// True if every stiffness is infinite (the chain alone holds the peg).
    pub fn is_rigid(&self) -> bool {
        [self.lateral, self.axial, self.tilt, self.twist]
            .iter()
            .all(|k| k.is_infinite())
    }
}

impl Default for ArmStructure {
    fn default() -> Self {
        Self::RIGID
    }
}

impl JointParams {
    /// The sensor and the peg between a rigid flange and the peg's rigid body, from
    /// their sources: lateral the Mini45's Kx in series with the peg's bending `3EI/L³`
    /// (a cantilever of `geometry`'s diameter and length, [`PEG_MODULUS`]; 1.95e7 N/m at
    /// 25.37 mm × 60 mm, so 1.54e7 in all); axial the Mini45's Kz in series with `EA/L`
    /// (5.8e8; 8.4e7 in all); tilt the Mini45's (the peg's bending is counted once, in
    /// the lateral term); twist *assumed* equal to tilt. The damping ratio 0.7 is the
    /// cell's existing, *assumed* value (no source; a bolted metal chain would be
    /// lighter damped, ζ of a few %, also unsourced).
    /// The `paper` profile's chain, behind the arm's own dynamics.
    pub fn sensor_and_peg(geometry: &Geometry) -> Self {
        let (d, l) = (geometry.peg_diameter, geometry.peg_length);
        let area = std::f64::consts::PI * d * d / 4.0;
        let second_moment = std::f64::consts::PI * d.powi(4) / 64.0;
        let bending = 3.0 * PEG_MODULUS * second_moment / l.powi(3);
        let axial = PEG_MODULUS * area / l;
        Self {
            lateral: series(&[MINI45_STIFFNESS.0, bending]),
            axial: series(&[MINI45_STIFFNESS.1, axial]),
            tilt: MINI45_TILT_STIFFNESS,
            twist: MINI45_TILT_STIFFNESS,
            damping_ratio: 0.7,
        }
    }

    /// [`Self::sensor_and_peg`] behind the survey's stiff arm ([`ArmStructure::STIFF`]:
    /// [`ARM_STRUCTURE_STIFFNESS`], *assumed*, a rigid wrist): the `stiff` cell's chain.
    /// At the default geometry 9.4e5 N/m lateral, 1.95e6 axial: the joint alone of
    /// docs/cell-parameters.md §2 (its 7.9e5 / 1.4e6 include the contact, which the
    /// physics models itself).
    pub fn stiff_chain(geometry: &Geometry) -> Self {
        Self::sensor_and_peg(geometry).behind(&ArmStructure::STIFF)
    }

    /// This chain behind the arm's `structure`: each stiffness in series with the arm's,
    /// the arm mode's damping ratio (the chain's own is shorted by its stiffness) unless
    /// the arm is rigid.
    pub fn behind(&self, structure: &ArmStructure) -> Self {
        if structure.is_rigid() {
            return *self;
        }
        // A rigid axis leaves the chain's stiffness as it is, to the bit.
        let behind = |chain: f64, arm: f64| match arm.is_infinite() {
            true => chain,
            false => series(&[chain, arm]),
        };
        Self {
            lateral: behind(self.lateral, structure.lateral),
            axial: behind(self.axial, structure.axial),
            tilt: behind(self.tilt, structure.tilt),
            twist: behind(self.twist, structure.twist),
            damping_ratio: structure.damping_ratio,
        }
    }

    /// A mount soft laterally (2 kN/m, as a remote-centre-compliance device gives) and
    /// axially (20 kN/m), default in tilt and twist: the tests' and benchmark's
    /// compliant insertion.
    pub fn soft() -> Self {
        Self {
            lateral: 2_000.0,
            axial: 20_000.0,
            ..Self::default()
        }
    }
}

/// The robot's position servo: commands take effect after a latency and are
/// followed by a critically damped second-order response of limited bandwidth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoParams {
    /// Latency from command to servo target, s (FANUC: a few 8 ms cycles).
    pub latency: f64,
    /// Bandwidth, Hz.
    pub bandwidth_hz: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            latency: 0.016,
            bandwidth_hz: 25.0,
        }
    }
}

/// What holds the chain's flange end: the robot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Drive {
    /// A kinematic position servo with [`CellConfig::servo`]'s latency and bandwidth
    /// (non-backdrivable): [`Cell::command_mount`] sets its target.
    #[default]
    Servo,
    /// A dynamic arm end under a Cartesian velocity PI at torque level
    /// ([`super::arm`]): [`Cell::command_twist`] sets its reference.
    VelocityPi(VelocityPi),
}

/// Everything that defines a virtual cell's physics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellConfig {
    /// Peg and hole.
    pub geometry: Geometry,
    /// Contact law.
    pub contact: ContactParams,
    /// Flange–peg compliance (the sensor and the peg). All-zero stiffness means a free
    /// peg.
    pub joint: JointParams,
    /// The arm's structure between its motor side and the flange.
    pub structure: ArmStructure,
    /// Robot servo (used by [`Drive::Servo`]).
    pub servo: ServoParams,
    /// What drives the mount.
    pub drive: Drive,
    /// Peg (plus sensor tool side) mass, kg.
    pub peg_mass: f64,
    /// Gravity along −z, m/s².
    pub gravity: f64,
    /// Integration substep, s (≤ 1e-4).
    pub substep: f64,
    /// The virtual Mini45's gauge noise, σ in gauge counts (read by the trial's sensor,
    /// not by the physics: the wrench it measures is the physics' plus this noise).
    pub gauge_noise_counts: f64,
}

impl Default for CellConfig {
    fn default() -> Self {
        Self {
            geometry: Geometry::default(),
            contact: ContactParams::default(),
            joint: JointParams::default(),
            structure: ArmStructure::RIGID,
            servo: ServoParams::default(),
            drive: Drive::Servo,
            peg_mass: 0.1,
            gravity: 9.81,
            substep: 5e-5,
            gauge_noise_counts: 0.0,
        }
    }
}

/// A contact with its friction anchor and the force it applied last substep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveContact {
    /// Geometry of the contact.
    pub contact: Contact,
    /// Tangential spring displacement (world, m).
    pub anchor: Vector3<f64>,
    /// Normal force magnitude, N.
    pub normal_force: f64,
    /// Tangential force (world), N.
    pub friction_force: Vector3<f64>,
    /// True while the contact sticks.
    pub sticking: bool,
}

/// The robot's servo state.
#[derive(Clone, Debug)]
struct Servo {
    pending: VecDeque<(f64, Isometry3<f64>)>,
    target: Isometry3<f64>,
    pose: Isometry3<f64>,
    linear: Vector3<f64>,
    angular: Vector3<f64>,
}

/// The virtual cell's mechanics.
#[derive(Clone, Debug)]
pub struct Cell {
    config: CellConfig,
    model: ContactModel,
    time: f64,
    /// The peg's tip frame in the world.
    pose: Isometry3<f64>,
    /// Velocity of the centre of mass, world.
    linear: Vector3<f64>,
    /// Angular velocity, world.
    angular: Vector3<f64>,
    /// The moving body: the peg, with the arm's link-side mass at its sensor origin.
    /// Its mass, kg, its centre's height above the tip, m, and its inertia about that
    /// centre in the peg frame.
    mass: f64,
    com_height: f64,
    inertia: Matrix3<f64>,
    /// The flange–peg chain behind the arm's structure ([`JointParams::behind`]).
    joint: JointParams,
    /// The force the link-side mass takes from the chain before the sensor (world, N):
    /// its weight and its inertia, from the last substep.
    link_load: Vector3<f64>,
    servo: Servo,
    /// The arm of a [`Drive::VelocityPi`] (its pose and velocity are `servo`'s).
    arm: Option<Arm>,
    /// The longest substep the flange–peg chain is stable at (∞ for a free peg).
    joint_substep: f64,
    contacts: Vec<ActiveContact>,
    scratch: Vec<Contact>,
    /// The contacts of the substep before, and which of them a contact has claimed
    /// (buffers kept between substeps).
    previous: Vec<ActiveContact>,
    claimed: Vec<bool>,
    tracker: Tracker,
    /// An upper bound on the peg's mobility `1/m + (r × n)ᵀ I⁻¹ (r × n)` at any of its
    /// points `r` from the centre of mass along any direction `n`, 1/kg.
    mobility_bound: f64,
    /// Joint damping coefficients (lateral, axial, tilt, twist), from the damping ratio.
    joint_damping: [f64; 4],
    joint_wrench: (Vector3<f64>, Vector3<f64>),
    /// An external force and moment applied at the tip (world), for force-controlled
    /// experiments (Whitney's jamming diagram).
    applied: (Vector3<f64>, Vector3<f64>),
}

impl Cell {
    /// A cell with the sensor origin (the top of the peg) mounted at `mount` and the
    /// peg hanging there at rest.
    pub fn new(config: CellConfig, mount: Isometry3<f64>) -> Self {
        let g = &config.geometry;
        let (r, l, peg) = (g.peg_diameter / 2.0, g.peg_length, config.peg_mass);
        // The peg, a cylinder, with the link-side mass a point at its sensor end.
        let link = config.structure.link_mass;
        let m = peg + link;
        // Without a link mass, the peg's own centre to the bit (the cells of before).
        let com_height = if link > 0.0 {
            (peg * l / 2.0 + link * l) / m
        } else {
            l / 2.0
        };
        let across = peg * (3.0 * r * r + l * l) / 12.0
            + peg * (com_height - l / 2.0).powi(2)
            + link * (l - com_height).powi(2);
        let inertia = Matrix3::from_diagonal(&Vector3::new(across, across, peg * r * r / 2.0));
        let pose = mount * Translation3::new(0.0, 0.0, -l);
        let j = config.joint.behind(&config.structure);
        // Tilt about the sensor end: the body's inertia about its end, I + m (l − z_c)².
        let end_inertia = inertia[(0, 0)] + m * (l - com_height).powi(2);
        let critical = |k: f64, mass: f64| 2.0 * j.damping_ratio * (k * mass).sqrt();
        let joint_damping = [
            critical(j.lateral, m),
            critical(j.axial, m),
            critical(j.tilt, end_inertia),
            critical(j.twist, inertia[(2, 2)]),
        ];
        let arm = match config.drive {
            Drive::Servo => None,
            Drive::VelocityPi(pi) => Some(Arm::new(pi, mount)),
        };
        // The chain's modes: the peg against a kinematic mount, or against the arm's
        // mass (the reduced mass).
        let reduced = |mass: f64, arm_mass: Option<f64>| match arm_mass {
            Some(a) => mass * a / (mass + a),
            None => mass,
        };
        let (arm_mass, arm_inertia) = match &arm {
            Some(a) => (Some(a.params.mass), Some(a.params.inertia)),
            None => (None, None),
        };
        let joint_substep = [
            (j.lateral, reduced(m, arm_mass), joint_damping[0]),
            (j.axial, reduced(m, arm_mass), joint_damping[1]),
            (j.tilt, reduced(end_inertia, arm_inertia), joint_damping[2]),
            (
                j.twist,
                reduced(inertia[(2, 2)], arm_inertia),
                joint_damping[3],
            ),
        ]
        .into_iter()
        .map(|(k, mass, c)| stable_substep(k, mass, c))
        .fold(f64::INFINITY, f64::min);
        Self {
            config,
            model: ContactModel::new(config.geometry),
            time: 0.0,
            pose,
            linear: Vector3::zeros(),
            angular: Vector3::zeros(),
            mass: m,
            com_height,
            inertia,
            joint: j,
            link_load: Vector3::zeros(),
            servo: Servo {
                pending: VecDeque::new(),
                target: mount,
                pose: mount,
                linear: Vector3::zeros(),
                angular: Vector3::zeros(),
            },
            arm,
            joint_substep,
            contacts: Vec::new(),
            scratch: Vec::new(),
            previous: Vec::new(),
            claimed: Vec::new(),
            tracker: ContactModel::new(config.geometry).tracker(),
            // |r × n| ≤ |r| ≤ the distance from the centre to a rim of an end face.
            mobility_bound: 1.0 / m
                + (com_height.max(l - com_height).powi(2) + r * r) / inertia.diagonal().min(),
            joint_damping,
            joint_wrench: (Vector3::zeros(), Vector3::zeros()),
            applied: (Vector3::zeros(), Vector3::zeros()),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &CellConfig {
        &self.config
    }

    /// The contact model (geometry queries).
    pub fn model(&self) -> &ContactModel {
        &self.model
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The peg's tip frame in the world.
    pub fn peg_pose(&self) -> Isometry3<f64> {
        self.pose
    }

    /// The peg's velocity in the world: its centre of mass's (m/s) and its angular
    /// velocity (rad/s).
    pub fn peg_velocity(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.linear, self.angular)
    }

    /// Where the robot currently holds the sensor origin.
    pub fn mount_pose(&self) -> Isometry3<f64> {
        self.servo.pose
    }

    /// Depth of the tip centre below the hole's top face, m.
    pub fn insertion_depth(&self) -> f64 {
        -self.pose.translation.z
    }

    /// The contacts of the last substep.
    pub fn contacts(&self) -> &[ActiveContact] {
        &self.contacts
    }

    /// Sets the peg's pose and velocity directly (tests, initial conditions).
    pub fn place_peg(&mut self, pose: Isometry3<f64>, linear: Vector3<f64>, angular: Vector3<f64>) {
        self.pose = pose;
        self.linear = linear;
        self.angular = angular;
        self.contacts.clear();
        self.tracker = self.model.tracker();
    }

    /// Applies a constant force and moment (world axes) at the peg tip from now on, as a
    /// force-controlled push would; zeros remove it.
    pub fn apply_at_tip(&mut self, force: Vector3<f64>, moment: Vector3<f64>) {
        self.applied = (force, moment);
    }

    /// Commands where the sensor origin should go; the servo takes it up after
    /// its latency. On a [`Drive::VelocityPi`] arm: the reference `x_c` jumps to
    /// `target` and stays there (a hold).
    pub fn command_mount(&mut self, target: Isometry3<f64>) {
        if let Some(arm) = self.arm.as_mut() {
            arm.command(target, Vector3::zeros(), Vector3::zeros());
            return;
        }
        let at = self.time + self.config.servo.latency;
        self.servo.pending.push_back((at, target));
    }

    /// The velocity reference of a [`Drive::VelocityPi`] arm: `x_c` is `reference` now
    /// and moves on at `linear` (m/s) and `angular` (rad/s), world frame, at the sensor
    /// origin, until the next command. Returns false (and does nothing) on a servo.
    pub fn command_twist(
        &mut self,
        reference: Isometry3<f64>,
        linear: Vector3<f64>,
        angular: Vector3<f64>,
    ) -> bool {
        match self.arm.as_mut() {
            Some(arm) => {
                arm.command(reference, linear, angular);
                true
            }
            None => false,
        }
    }

    /// New gains `K_P` (N·s/m, N·m·s/rad) and `K_I` (N/m, N·m/rad) for a
    /// [`Drive::VelocityPi`] arm, from its next sample on: a hand that stiffens about
    /// the force it holds (the reference moves so the spring's force is unchanged).
    /// Returns false (and does nothing) on a servo.
    pub fn retune_arm(&mut self, kp: (f64, f64), ki: (f64, f64)) -> bool {
        match self.arm.as_mut() {
            Some(arm) => {
                arm.retune(&self.servo.pose, kp, ki);
                true
            }
            None => false,
        }
    }

    /// The reference pose `x_c` of a [`Drive::VelocityPi`] arm.
    pub fn arm_reference(&self) -> Option<Isometry3<f64>> {
        self.arm.as_ref().map(Arm::reference)
    }

    /// The mount's velocity (world, at the sensor origin): linear, angular.
    pub fn mount_velocity(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.servo.linear, self.servo.angular)
    }

    /// What the F/T sensor reads: the wrench the peg exerts on the flange side,
    /// i.e. the load from the environment (and gravity) on the peg, at the sensor
    /// origin, in the sensor (= peg) frame: `[F; M]`, N and N·m (f64 physics state, as
    /// the virtual sensor takes it: `tools::devices::virtual_mini45::LoadSource`).
    /// With an arm's link-side mass on the body, the sensor sits between it and the
    /// peg: it reads the chain's force less what the link mass takes (its weight and
    /// inertia; a point at the sensor origin, so no moment about it).
    pub fn sensor_wrench(&self) -> [f64; 6] {
        let rt = self.pose.rotation.inverse();
        let f = rt * -(self.joint_wrench.0 - self.link_load);
        let m = rt * -self.joint_wrench.1;
        [f.x, f.y, f.z, m.x, m.y, m.z]
    }

    /// Kinetic + gravitational + elastic (joint and contact) energy, J.
    pub fn energy(&self) -> f64 {
        let m = self.mass;
        let rot = self.pose.rotation.to_rotation_matrix();
        let inertia_w = rot.matrix() * self.inertia * rot.matrix().transpose();
        let kinetic = 0.5 * m * self.linear.norm_squared()
            + 0.5 * self.angular.dot(&(inertia_w * self.angular));
        let gravity = m * self.config.gravity * self.com().z;
        let contact: f64 = self
            .contacts
            .iter()
            .map(|c| {
                0.5 * self.config.contact.stiffness * c.contact.depth.powi(2)
                    + 0.5 * self.config.contact.tangential_stiffness * c.anchor.norm_squared()
            })
            .sum();
        let (e_p, e_r) = self.joint_error();
        let j = &self.joint;
        let rt = self.pose.rotation.inverse();
        let (lp, lr) = (rt * e_p, rt * e_r);
        let joint = 0.5 * (j.lateral * (lp.x * lp.x + lp.y * lp.y) + j.axial * lp.z * lp.z)
            + 0.5 * (j.tilt * (lr.x * lr.x + lr.y * lr.y) + j.twist * lr.z * lr.z);
        let arm = self.arm.as_ref().map_or(0.0, |a| {
            0.5 * a.params.mass * self.servo.linear.norm_squared()
                + 0.5 * a.params.inertia * self.servo.angular.norm_squared()
        });
        kinetic + gravity + contact + joint + arm
    }

    fn com(&self) -> Vector3<f64> {
        self.on_axis(self.com_height)
    }

    fn attachment(&self) -> Vector3<f64> {
        self.on_axis(self.config.geometry.peg_length)
    }

    /// The point of the peg's axis `height` above its tip, by the rotation matrix's
    /// column (cheaper than a quaternion rotation of the point; the substep needs two).
    fn on_axis(&self, height: f64) -> Vector3<f64> {
        let axis = self
            .pose
            .rotation
            .to_rotation_matrix()
            .into_inner()
            .column(2)
            .into_owned();
        self.pose.translation.vector + axis * height
    }

    /// Position and rotation (axis-angle) of the mount relative to the peg's attachment.
    fn joint_error(&self) -> (Vector3<f64>, Vector3<f64>) {
        let e_p = self.servo.pose.translation.vector - self.attachment();
        let e_r = rotation_vector(&(self.servo.pose.rotation * self.pose.rotation.inverse()));
        (e_p, e_r)
    }

    /// Advances by `duration` seconds in whole substeps.
    /// A stiff chain ([`JointParams::sensor_and_peg`]) asks for shorter substeps than
    /// [`CellConfig::substep`]: they are cut so that every chain mode stays within
    /// semi-implicit Euler's stability (see `stable_substep`); the soft and default
    /// mounts never are.
    pub fn advance(&mut self, duration: f64) {
        let n = (duration / self.config.substep)
            .round()
            .max((duration / self.joint_substep).ceil())
            .max(1.0) as usize;
        let dt = duration / n as f64;
        for _ in 0..n {
            match self.damping_split(dt) {
                1 => self.substep(dt),
                split => {
                    for _ in 0..split {
                        self.substep(dt / split as f64);
                    }
                }
            }
        }
    }

    /// How many pieces the next substep of `dt` must be cut into for the explicit
    /// contact damping to stay within budget: the Hunt–Crossley damping
    /// `1.5 k α δ` grows with the depth, and a wedged peg (two contacts 50 µm deep
    /// on opposite walls, 250 N each) asks `dt · λmax(M⁻¹C)` of about 1.3, where
    /// semi-implicit Euler needs under 2 in theory and oscillated and blew up in
    /// practice. The bound is the trace `dt · Σ c_i w_i` (`w_i`: the peg's
    /// mobility along contact `i`'s normal at its point), from the last substep's
    /// contacts; with micrometre depths it stays far under [`DAMPING_BUDGET`] and
    /// the substep is not cut (results to the bit as without the rule).
    fn damping_split(&self, dt: f64) -> usize {
        let p = self.config.contact;
        let per_depth = dt * 1.5 * p.stiffness * p.hunt_crossley;
        // First with the largest mobility any point of the peg has: shallow contacts
        // (under about 9 µm in all) pass here without their levers.
        let depths: f64 = self.contacts.iter().map(|a| a.contact.depth).sum();
        if per_depth * depths * self.mobility_bound <= DAMPING_BUDGET {
            return 1;
        }
        let com = self.com();
        let rt = self.pose.rotation.inverse();
        let inertia = self.inertia.diagonal();
        let mut load = 0.0;
        for a in &self.contacts {
            let arm = rt * (a.contact.point - com).cross(&a.contact.normal);
            let mobility = 1.0 / self.mass + arm.component_mul(&arm).component_div(&inertia).sum();
            load += a.contact.depth * mobility;
        }
        let b = per_depth * load;
        if b <= DAMPING_BUDGET {
            1
        } else {
            ((b / DAMPING_BUDGET).ceil() as usize).min(MAX_SPLIT)
        }
    }

    fn substep(&mut self, dt: f64) {
        if self.arm.is_none() {
            self.step_servo(dt);
        }
        let m = self.mass;
        let rot = self.pose.rotation.to_rotation_matrix();
        let r = rot.matrix();
        let com = self.com();

        // The joint: a spring-damper between the mount and the peg's sensor end,
        // diagonal in the peg frame.
        let j = self.joint;
        let arm = self.attachment() - com;
        let (e_p, e_r) = self.joint_error();
        let v_end = self.linear + self.angular.cross(&arm);
        let rt = r.transpose();
        let (e_p_local, v_local) = (rt * e_p, rt * (self.servo.linear - v_end));
        let (e_r_local, w_local) = (rt * e_r, rt * (self.servo.angular - self.angular));
        let c = &self.joint_damping;
        let f_joint = r * Vector3::new(
            j.lateral * e_p_local.x + c[0] * v_local.x,
            j.lateral * e_p_local.y + c[0] * v_local.y,
            j.axial * e_p_local.z + c[1] * v_local.z,
        );
        let t_joint = r * Vector3::new(
            j.tilt * e_r_local.x + c[2] * w_local.x,
            j.tilt * e_r_local.y + c[2] * w_local.y,
            j.twist * e_r_local.z + c[3] * w_local.z,
        );
        self.joint_wrench = (f_joint, t_joint);
        // What the chain puts on the arm end (about its origin): the opposite force at
        // the peg's attachment, the opposite torque.
        let reaction = (-f_joint, e_p.cross(&f_joint) - t_joint);

        let tip_arm = self.pose.translation.vector - com;
        let mut force = f_joint + self.applied.0 + Vector3::new(0.0, 0.0, -m * self.config.gravity);
        let mut torque =
            t_joint + arm.cross(&f_joint) + tip_arm.cross(&self.applied.0) + self.applied.1;

        // Contacts, with friction anchors carried over from the last substep.
        self.scratch.clear();
        // Any point of the peg moves at most |v| + |ω|·(its distance from the centre of
        // mass, under 50 mm); doubled for what it may gain before the next full search.
        let speed_bound = 2.0 * (self.linear.norm() + self.angular.norm() * 0.05) + 1e-3;
        self.model.track(
            &self.pose,
            self.time,
            speed_bound,
            &mut self.tracker,
            &mut self.scratch,
        );
        let p = self.config.contact;
        // Last substep's contacts move to `previous` (its buffer reused, no allocation).
        std::mem::swap(&mut self.contacts, &mut self.previous);
        self.contacts.clear();
        let previous = &self.previous;
        self.claimed.clear();
        self.claimed.resize(previous.len(), false);
        let claimed = &mut self.claimed;
        for c in &self.scratch {
            let lever = c.point - com;
            let v_point = self.linear + self.angular.cross(&lever);
            let v_n = v_point.dot(&c.normal);
            let rate = -v_n * c.slope; // penetration rate
            let normal_force =
                (p.stiffness * c.depth * c.slope * (1.0 + 1.5 * p.hunt_crossley * rate)).max(0.0);
            let v_t = v_point - c.normal * v_n;
            // The nearest unclaimed contact of the same edge carries its anchor over.
            let mut nearest: Option<(usize, f64)> = None;
            for (i, o) in previous.iter().enumerate() {
                if claimed[i] || o.contact.feature != c.feature {
                    continue;
                }
                let gap = angle_gap(o.contact.angle, c.angle);
                if gap < 0.3 && nearest.is_none_or(|(_, g)| gap < g) {
                    nearest = Some((i, gap));
                }
            }
            let carried = nearest.map_or(Vector3::zeros(), |(i, _)| {
                claimed[i] = true;
                previous[i].anchor
            });
            let mut anchor = carried - c.normal * carried.dot(&c.normal) + v_t * dt;
            // Light tangential damping (ratio 0.1 on the tip's effective mass, about
            // 20 g through the peg's rotation): enough to kill stick chatter, small
            // enough for the explicit substep.
            let damping = 2.0 * 0.1 * (p.tangential_stiffness * TIP_EFFECTIVE_MASS).sqrt();
            let mut friction = -anchor * p.tangential_stiffness - v_t * damping;
            let limit = p.friction * normal_force;
            let sticking = friction.norm() <= limit;
            if !sticking {
                friction *= limit / friction.norm();
                anchor = -friction / p.tangential_stiffness;
            }
            let f = c.normal * normal_force + friction;
            force += f;
            torque += lever.cross(&f);
            self.contacts.push(ActiveContact {
                contact: *c,
                anchor,
                normal_force,
                friction_force: friction,
                sticking,
            });
        }

        // Semi-implicit Euler: velocities first, then positions with the new velocities.
        self.linear += force * (dt / m);
        // Euler's equations in the peg frame, where the inertia is diagonal.
        let w_local = rt * self.angular;
        let inertia = self.inertia.diagonal();
        let torque_local = rt * torque - w_local.cross(&inertia.component_mul(&w_local));
        let angular_acceleration = r * torque_local.component_div(&inertia);
        self.angular += angular_acceleration * dt;
        if self.config.structure.link_mass > 0.0 {
            // The link mass at the sensor origin: what the chain spends on it, its weight
            // and its acceleration there (rigid-body kinematics of the attachment point).
            let at = self.angular.cross(&self.angular.cross(&arm));
            let acceleration = force / m + angular_acceleration.cross(&arm) + at;
            let gravity = Vector3::new(0.0, 0.0, -self.config.gravity);
            self.link_load = (acceleration - gravity) * self.config.structure.link_mass;
        }
        let new_com = com + self.linear * dt;
        let new_rot = turn(self.angular * dt) * self.pose.rotation;
        let half = Vector3::new(0.0, 0.0, self.com_height);
        self.pose = Isometry3::from_parts(Translation3::from(new_com - new_rot * half), new_rot);
        if let Some(arm) = self.arm.as_mut() {
            // Gravity compensation of the payload (peg and sensor, with the link-side
            // mass the arm's own model knows: the body's mass at its centre), from the
            // arm's own pose as a controller's payload model would.
            let s = &mut self.servo;
            let weight = Vector3::new(0.0, 0.0, m * self.config.gravity);
            let below = self.config.geometry.peg_length - self.com_height;
            let centre = s.pose.rotation * Vector3::new(0.0, 0.0, -below);
            let gravity = (weight, centre.cross(&weight));
            let state = ArmState {
                pose: &mut s.pose,
                linear: &mut s.linear,
                angular: &mut s.angular,
            };
            arm.substep(self.time, dt, state, gravity, reaction);
        }
        self.time += dt;
    }

    fn step_servo(&mut self, dt: f64) {
        let s = &mut self.servo;
        while let Some((at, target)) = s.pending.front() {
            if *at > self.time {
                break;
            }
            s.target = *target;
            s.pending.pop_front();
        }
        let wn = std::f64::consts::TAU * self.config.servo.bandwidth_hz;
        let e_p = s.target.translation.vector - s.pose.translation.vector;
        let e_r = rotation_vector(&(s.target.rotation * s.pose.rotation.inverse()));
        s.linear += (e_p * wn * wn - s.linear * 2.0 * wn) * dt;
        s.angular += (e_r * wn * wn - s.angular * 2.0 * wn) * dt;
        s.pose = Isometry3::from_parts(
            Translation3::from(s.pose.translation.vector + s.linear * dt),
            turn(s.angular * dt) * s.pose.rotation,
        );
    }
}

/// The longest substep at which semi-implicit Euler keeps a spring `k` on `mass` with
/// damping `c` stable with a factor of two to spare: with `u = ωh`, ζ the damping ratio,
/// the update is stable for `u (ζ + √(ζ² + 1)) < 2` (from its characteristic polynomial
/// `z² − (2 − 2ζu − u²) z + 1 − 2ζu`); this asks for ≤ 1. ∞ for no spring.
fn stable_substep(k: f64, mass: f64, c: f64) -> f64 {
    if !(k > 0.0 && mass > 0.0) {
        return f64::INFINITY;
    }
    let omega = (k / mass).sqrt();
    let zeta = c / (2.0 * (k * mass).sqrt());
    1.0 / (omega * (zeta + (zeta * zeta + 1.0).sqrt()))
}

/// A feature's name for reports.
pub fn feature_name(f: Feature) -> &'static str {
    match f {
        Feature::PegTipRim => "peg tip rim",
        Feature::PegChamferRim => "peg chamfer rim",
        Feature::HoleTopCorner => "hole top corner",
        Feature::HoleBoreCorner => "bore entrance edge",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The servo path is bit for bit what it was for the mounts that existed before the
    /// stiff chains: none of them asks for a substep under the configured 50 µs.
    #[test]
    fn existing_mounts_are_never_cut_and_stiff_chains_are() {
        let at = |joint: JointParams| {
            let config = CellConfig {
                joint,
                ..CellConfig::default()
            };
            Cell::new(config, Isometry3::translation(0.0, 0.0, 0.1)).joint_substep
        };
        let hand = JointParams {
            lateral: 800.0,
            axial: 3_000.0,
            tilt: 4.0,
            twist: 4.0,
            damping_ratio: 0.8,
        };
        for joint in [JointParams::default(), JointParams::soft(), hand] {
            assert!(at(joint) > 5e-5, "{joint:?}: {}", at(joint));
        }
        let g = Geometry::default();
        for joint in [
            JointParams::stiff_chain(&g),
            JointParams::sensor_and_peg(&g),
        ] {
            assert!(at(joint) < 5e-5, "{joint:?}: {}", at(joint));
        }
    }

    #[test]
    fn the_stable_substep_is_half_of_semi_implicit_eulers_limit() {
        // Undamped: ωh < 2 is the limit; the rule asks ωh ≤ 1.
        assert!((stable_substep(1e6, 1.0, 0.0) - 1e-3).abs() < 1e-12);
        // Critically damped (ζ = 1): u (1 + √2) ≤ 1.
        let c = 2.0 * (1e6f64).sqrt();
        let h = stable_substep(1e6, 1.0, c);
        assert!((h * 1e3 * (1.0 + 2f64.sqrt()) - 1.0).abs() < 1e-12);
        assert_eq!(stable_substep(0.0, 1.0, 0.0), f64::INFINITY);
    }
}

#[cfg(test)]
mod arm_structure_tests {
    use super::*;

    /// The calibrated LR Mate's figures (tools::cell::robot::lr_mate_structure at 3.12e4 N/m),
    /// written out: this module cannot see the robot's.
    fn arm() -> ArmStructure {
        ArmStructure {
            lateral: 3.12e4,
            axial: 3.12e4,
            tilt: 377.52,
            twist: 377.52,
            damping_ratio: 0.0,
            link_mass: 0.0577,
        }
    }

    /// A cell on the sensor–peg chain behind `structure`, held by a still servo far from
    /// the hole.
    fn cell(structure: ArmStructure, gravity: f64) -> Cell {
        let geometry = Geometry::default();
        let config = CellConfig {
            joint: JointParams::sensor_and_peg(&geometry),
            structure,
            gravity,
            ..CellConfig::default()
        };
        Cell::new(config, Isometry3::translation(0.05, 0.0, 0.1))
    }

    #[test]
    fn a_rigid_arm_leaves_the_chain_as_it_is() {
        let g = Geometry::default();
        let chain = JointParams::sensor_and_peg(&g);
        assert_eq!(chain.behind(&ArmStructure::RIGID), chain);
        // In series: 1/k = 1/k_chain + 1/k_arm, the arm's ζ in place of the chain's.
        let behind = chain.behind(&arm());
        let expected = 1.0 / (1.0 / chain.lateral + 1.0 / 3.12e4);
        assert!((behind.lateral / expected - 1.0).abs() < 1e-12);
        assert_eq!(behind.damping_ratio, 0.0);
    }

    #[test]
    fn the_sensor_reads_the_pegs_weight_not_the_links() {
        // At rest (the sag rung out under a heavy damping) the chain holds peg and
        // link, m g, and the sensor reads only the peg hanging below it, m_p g.
        let structure = ArmStructure {
            damping_ratio: 0.5,
            ..arm()
        };
        let mut c = cell(structure, 9.81);
        c.advance(0.5);
        let f = c.sensor_wrench();
        assert!((f[2] + 0.1 * 9.81).abs() < 1e-6, "{f:?}");
        assert!((c.joint_wrench.0.z - 0.1577 * 9.81).abs() < 1e-6);
    }

    #[test]
    fn the_arm_mode_rings_at_the_closed_form_frequency_and_keeps_its_energy() {
        // No gravity, no damping: the body (peg + link) displaced 20 µm axially on the
        // series spring oscillates at √(k / (m_p + m_l)) and its energy stays put
        // (semi-implicit Euler: bounded, O(dt)).
        let mut c = cell(arm(), 0.0);
        let start = c.peg_pose();
        let k = c.joint.axial;
        let m = 0.1 + 0.0577;
        let shifted = Isometry3::translation(0.0, 0.0, -20e-6) * start;
        c.place_peg(shifted, Vector3::zeros(), Vector3::zeros());
        let e0 = c.energy();
        let expected = (k / m).sqrt() / std::f64::consts::TAU;
        let dt = 1e-5;
        let (mut crossings, mut last, mut worst) = (Vec::new(), f64::NAN, 0.0f64);
        for i in 0..20_000 {
            c.advance(dt);
            let z = c.peg_pose().translation.z - start.translation.z;
            if last < 0.0 && z >= 0.0 {
                crossings.push(i as f64 * dt);
            }
            last = z;
            worst = worst.max((c.energy() - e0).abs() / e0);
        }
        let periods = (crossings.len() - 1) as f64;
        let measured = periods / (crossings[crossings.len() - 1] - crossings[0]);
        assert!(
            (measured / expected - 1.0).abs() < 0.01,
            "{measured} Hz against {expected} Hz"
        );
        assert!(worst < 0.02, "energy moved by {worst} of itself");
        // The sensor sees the peg's part of the chain force: m_p/(m_p + m_l) of it.
        let f = c.sensor_wrench()[2];
        let chain = -c.joint_wrench.0.z;
        assert!((f / chain - 0.1 / m).abs() < 0.02, "{f} of {chain}");
    }
}
