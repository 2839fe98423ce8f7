//! The virtual cell wired together: the peg-hole physics follows the flange the
//! virtual FANUC commands, and the virtual Mini45 reads the wrench the physics puts
//! through the sensor; or, without a FANUC, the physics' own arm takes the controller's
//! setpoints as its velocity reference ([`ArmLink`], the `paper` profile).
//!
//! Each robot cycle the [`PhysicsHook`] takes the commanded flange pose, moves the
//! physics' mount (the sensor origin) there, advances the physics by one cycle, and
//! publishes the sensor's load in a [`SharedLoad`], which a [`VirtualMini45`] samples
//! whenever it is polled. In lock-step this makes the whole cell deterministic.
//!
//! [`VirtualMini45`]: crate::devices::virtual_mini45::VirtualMini45

use std::sync::{Arc, Mutex};

use host::controller::{Motion, Reported, StopReason};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::cell::physics::sim::{Cell, CellConfig};
use crate::devices::virtual_fanuc::Cycle;
use crate::devices::virtual_mini45::LoadSource;

/// Where things are: the hole in the robot's world frame, and the sensor origin on the
/// flange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// The hole frame (axis z up, top face at z = 0) in the FANUC world frame.
    pub hole_in_world: Isometry3<f64>,
    /// The sensor frame (z pointing from the peg tip up to the sensor) in the flange
    /// frame (z pointing out of the flange, towards the tool).
    pub sensor_in_flange: Isometry3<f64>,
}

impl Layout {
    /// The sensor `sensor_offset` m out along the flange's z, its z axis flipped to point
    /// back at the flange (up the peg).
    pub fn sensor_on_flange(sensor_offset: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, sensor_offset),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        )
    }

    /// A hole straight below a flange pose (`flange_home` pointing down), with the peg's
    /// tip `clearance` m above its top face and its axis on the hole's.
    pub fn below(
        flange_home: &Isometry3<f64>,
        sensor_offset: f64,
        peg_length: f64,
        clearance: f64,
    ) -> Self {
        let sensor_in_flange = Self::sensor_on_flange(sensor_offset);
        let tip = flange_home * sensor_in_flange * Translation3::new(0.0, 0.0, -peg_length);
        Self {
            hole_in_world: tip * Translation3::new(0.0, 0.0, -clearance),
            sensor_in_flange,
        }
    }

    /// The same layout with the hole moved by `offset` (m) along its own x and y: the
    /// peg tip at home is then off its axis by minus that.
    pub fn offset(self, offset: [f64; 2]) -> Self {
        Self {
            hole_in_world: self.hole_in_world * Translation3::new(offset[0], offset[1], 0.0),
            ..self
        }
    }

    /// The sensor origin's pose in the hole frame for a flange pose in the world.
    pub fn mount(&self, flange: &Isometry3<f64>) -> Isometry3<f64> {
        self.hole_in_world.inverse() * flange * self.sensor_in_flange
    }

    /// The flange pose in the world for a sensor origin's pose in the hole frame.
    pub fn flange(&self, mount: &Isometry3<f64>) -> Isometry3<f64> {
        self.hole_in_world * mount * self.sensor_in_flange.inverse()
    }
}

/// The sensor's load as the physics last computed it, shared with a virtual sensor
/// (f64 physics state, sensor frame: see [`LoadSource::wrench`]).
#[derive(Clone, Debug, Default)]
pub struct SharedLoad(Arc<Mutex<[f64; 6]>>);

impl SharedLoad {
    /// Publishes a new load (N, N·m, sensor frame).
    pub fn set(&self, wrench: [f64; 6]) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = wrench;
    }

    /// The current load.
    pub fn get(&self) -> [f64; 6] {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl LoadSource for SharedLoad {
    fn wrench(&mut self, _t_us: u64) -> [f64; 6] {
        self.get()
    }
}

/// Runs the physics one robot cycle per FANUC cycle.
pub struct PhysicsHook {
    cell: Arc<Mutex<Cell>>,
    load: SharedLoad,
    layout: Layout,
    cycle: f64,
}

impl PhysicsHook {
    /// Physics with `config`, the robot's flange at `flange_home`, cycles of `cycle` s.
    pub fn new(
        config: CellConfig,
        layout: Layout,
        flange_home: &Isometry3<f64>,
        cycle: f64,
    ) -> Self {
        let cell = Cell::new(config, layout.mount(flange_home));
        let load = SharedLoad::default();
        load.set(cell.sensor_wrench());
        Self {
            cell: Arc::new(Mutex::new(cell)),
            load,
            layout,
            cycle,
        }
    }

    /// The physics, to inspect (depth, contacts) from another thread.
    pub fn cell(&self) -> Arc<Mutex<Cell>> {
        self.cell.clone()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Cell> {
        self.cell.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The load a virtual sensor should read.
    pub fn load(&self) -> SharedLoad {
        self.load.clone()
    }

    /// Lets the peg settle on its mount for `duration` s with the robot still (before a
    /// trial, so the sensor's bias is taken at rest).
    pub fn settle(&mut self, duration: f64) {
        let mut cell = self.cell.lock().unwrap_or_else(|e| e.into_inner());
        cell.advance(duration);
        self.load.set(cell.sensor_wrench());
    }

    /// One robot cycle: follow the commanded flange, advance, publish the sensor load.
    pub fn on_cycle(&mut self, cycle: &Cycle) {
        let mut cell = self.cell.lock().unwrap_or_else(|e| e.into_inner());
        cell.command_mount(self.layout.mount(&cycle.flange));
        cell.advance(self.cycle);
        self.load.set(cell.sensor_wrench());
    }
}

/// The `paper` profile's transport: the controller's flange setpoints become the velocity
/// reference of the physics' arm ([`crate::cell::physics::sim::Drive::VelocityPi`]), one cycle
/// at a time, in lock-step with the controller (no Stream Motion).
///
/// Each cycle the setpoint `x_c,k+1` (the flange pose the controller integrated from its
/// shaped twist) is handed to the arm as `x_c = x_c,k` moving at
/// `ẋ_c = (x_c,k+1 − x_c,k) / T` (at the sensor origin, hole frame): exactly the shaped
/// twist the controller integrated, at the arm end. [`Motion::next`] advances the
/// physics by the cycle `T` and publishes the sensor's load.
pub struct ArmLink {
    cell: Arc<Mutex<Cell>>,
    load: SharedLoad,
    layout: Layout,
    cycle: f64,
    /// `x_c` at the start of the coming cycle (hole frame, sensor origin).
    reference: Isometry3<f64>,
    /// The setpoint for the end of the coming cycle, once sent.
    pending: Option<Isometry3<f64>>,
    seq: u32,
    commands: u64,
    /// An extra tip angular velocity each cycle (analysis only: [`TipTwist`]).
    tip_twist: Option<TipTwist>,
    /// The rigid motion the extra twists have added so far, applied to every setpoint
    /// (hole frame): the arm's reference is `offset · setpoint`.
    offset: Isometry3<f64>,
}

/// An extra angular velocity of the peg's tip (rad/s, hole frame), computed each cycle
/// from the physics' state and added to the controller's commanded tip twist (the tip's
/// linear velocity unchanged): a test and analysis facility (e.g. an oracle that rights
/// the peg from its true tilt, `crate::experiment::tilt`), never part of a controller.
pub type TipTwist = Box<dyn FnMut(&Cell) -> [f64; 3]>;

impl ArmLink {
    /// The arm of `hook`'s physics (which must have a velocity-PI drive), cycles of
    /// `cycle` s.
    pub fn new(hook: &PhysicsHook, cycle: f64) -> Self {
        let reference = hook.lock().mount_pose();
        Self {
            cell: hook.cell(),
            load: hook.load(),
            layout: hook.layout,
            cycle,
            reference,
            pending: None,
            seq: 0,
            commands: 0,
            tip_twist: None,
            offset: Isometry3::identity(),
        }
    }

    /// The same link with `twist` added to every cycle's commanded tip twist: each
    /// setpoint is turned by `twist`'s angular velocity over the cycle about the
    /// commanded tip, on top of what the extra twists have turned it by so far.
    pub fn with_tip_twist(mut self, twist: TipTwist) -> Self {
        self.tip_twist = Some(twist);
        self
    }

    /// Setpoints commanded so far.
    pub fn commands(&self) -> u64 {
        self.commands
    }

    /// Cycles run so far.
    pub fn cycles(&self) -> u32 {
        self.seq
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Cell> {
        self.cell.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Hands `x_c` (now `self.reference`) moving towards `target` over one cycle.
    fn reference_towards(&mut self, target: Isometry3<f64>) {
        let from = self.reference;
        let linear = (target.translation.vector - from.translation.vector) / self.cycle;
        let angular = (target.rotation * from.rotation.inverse()).scaled_axis() / self.cycle;
        self.lock().command_twist(from, linear, angular);
        self.pending = Some(target);
    }

    fn run_cycle(&mut self) {
        let mut cell = self.cell.lock().unwrap_or_else(|e| e.into_inner());
        cell.advance(self.cycle);
        self.load.set(cell.sensor_wrench());
        drop(cell);
        if let Some(target) = self.pending.take() {
            self.reference = target;
        }
        self.seq = self.seq.wrapping_add(1);
    }
}

impl Motion for ArmLink {
    fn start(&mut self) -> Result<Reported, StopReason> {
        // The robot starts from where its reference holds it.
        let mount = {
            let cell = self.lock();
            cell.arm_reference().unwrap_or_else(|| cell.mount_pose())
        };
        self.reference = mount;
        self.pending = None;
        // In the controller's frame: its setpoints are turned by `offset` on the way out.
        Ok(Reported {
            flange: self.layout.flange(&(self.offset.inverse() * mount)),
            seq: self.seq,
        })
    }

    fn send(&mut self, flange: &Isometry3<f64>) -> Result<(), StopReason> {
        let mut target = self.offset * self.layout.mount(flange);
        if let Some(twist) = self.tip_twist.as_mut() {
            let (w, length) = {
                let cell = self.cell.lock().unwrap_or_else(|e| e.into_inner());
                (twist(&cell), cell.config().geometry.peg_length)
            };
            // A zero twist leaves the setpoint untouched, bit for bit (a probe only).
            if w != [0.0; 3] {
                let tip = target * nalgebra::Point3::new(0.0, 0.0, -length);
                let turn = UnitQuaternion::from_scaled_axis(Vector3::from(w) * self.cycle);
                let about_tip =
                    Translation3::from(tip.coords) * turn * Translation3::from(-tip.coords);
                self.offset = about_tip * self.offset;
                target = about_tip * target;
            }
        }
        self.reference_towards(target);
        self.commands += 1;
        Ok(())
    }

    /// The arm's own pose as its encoders would report it (not the reference: under a
    /// velocity loop with a small `K_I` the arm falls behind a reference it cannot
    /// follow against a contact).
    fn next(&mut self) -> Result<Reported, StopReason> {
        self.run_cycle();
        let mount = self.lock().mount_pose();
        Ok(Reported {
            flange: self.layout.flange(&mount),
            seq: self.seq,
        })
    }

    /// The reference stops where it is: the PI holds the arm there.
    fn stop(&mut self) {
        let reference = self.reference;
        self.lock()
            .command_twist(reference, Vector3::zeros(), Vector3::zeros());
        self.pending = None;
    }

    /// The hold pose as the last setpoint, one cycle to get there, then held.
    fn finish(&mut self, hold: &Isometry3<f64>) -> Result<(), StopReason> {
        self.send(hold)?;
        self.run_cycle();
        self.stop();
        Ok(())
    }
}
