//! One insertion, one robot cycle at a time: the paper's admittance loop with the
//! cell's limits around it.
//!
//! Each cycle, [`Insertion::step`] takes the newest sensor sample and returns the next
//! flange setpoint (or the end of the trial):
//! 1. the supervisor accepts the sample (present, fresh, clean, finite);
//! 2. the wrench is moved from the sensor to the peg tip (the shared transform) and
//!    checked against the force and torque limits;
//! 3. the shared admittance law (GMR + feed law, `ω_z = 0`, speed and acceleration
//!    limits) gives the tip twist;
//! 4. a jerk limit shapes the twist (Stream Motion faults on joint jerk; a torque-level
//!    loop sets it infinite);
//! 5. the twist is integrated into the commanded tip pose, and the flange pose that
//!    puts the tip there is checked against the workspace box;
//! 6. progress along the insertion axis, of the tip where the robot reports its flange
//!    (not where it was commanded: a compliant or lagging robot falls behind), decides
//!    success, jam or timeout.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use shared::admittance::{AdmittanceLaw, FeedLaw, TwistLimits};
use shared::frames::{Sensor, Tip, Transform, Twist, Wrench};
use shared::gmr::{CELL_CAPACITY, CellGmr};

use super::search::{Search, SearchSettings};
use super::supervisor::{
    LawError, SensorFault, SensorSample, SetupError, StopReason, Supervisor, SupervisorLimits,
};

/// The jerk limits of a Stream Motion robot's twist, linear (m/s³) and angular
/// (rad/s³): the interface faults on joint jerk (*assumed* against the virtual mirror's
/// unverified tables, docs/controller.md). [`InsertionSettings::paper`]'s.
pub const STREAM_MOTION_JERK: (f64, f64) = (5.0, 20.0);
/// The jerk limits of a torque-level velocity loop: none. Theorem 1's velocity PI takes
/// the admittance block's `ẋ_c` as it comes, so only the law's acceleration limits shape it.
pub const TORQUE_LEVEL_JERK: (f64, f64) = (f64::INFINITY, f64::INFINITY);

/// Everything one insertion is configured with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InsertionSettings {
    /// The peg tip in the sensor frame (the wrench transform).
    pub sensor_to_tip: Transform<Sensor, Tip>,
    /// The sensor frame in the flange frame.
    pub sensor_in_flange: Isometry3<f64>,
    /// The feed along the peg axis.
    pub feed: FeedLaw,
    /// Speed and acceleration limits of the tip twist.
    pub limits: TwistLimits,
    /// Jerk limits of the tip twist: linear (m/s³) and angular (rad/s³); `∞` shapes
    /// nothing beyond the law's acceleration limits (a torque-level loop, which has no
    /// interface to fault on jerk).
    pub jerk: (f64, f64),
    /// Robot cycle, s.
    pub cycle: f64,
    /// Distance from the tip at the start pose to the hole's top face, along the
    /// peg axis, m.
    pub approach: f64,
    /// Depth below the top face that ends the trial in success, m.
    pub depth: f64,
    /// The trial jams when the depth has not grown by `jam_progress` in `jam_time`.
    pub jam_time: f64,
    /// See `jam_time`, m.
    pub jam_progress: f64,
    /// The trial times out after this long, s.
    pub timeout: f64,
    /// A tip force above this marks contact (for the contact statistics), N.
    pub contact_force: f32,
    /// The safety limits.
    pub supervisor: SupervisorLimits,
    /// A feed speed that varies with depth (beyond the paper); `None`: the feed law's.
    pub schedule: Option<FeedSchedule>,
    /// A spiral search when the tip lands on the top face (beyond the paper).
    pub search: Option<SearchSettings>,
}

/// The feed speed by depth: slow through the zone where the peg meets the chamfer and
/// the bore's edge (the force overshoots by the speed times the loop delay), fast below
/// it, where the feed law still slows it as the axial force grows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedSchedule {
    /// Depths (m, below the top face) between which the peg goes slowly.
    pub contact_zone: (f64, f64),
    /// Feed speed there, m/s.
    pub contact_speed: f32,
    /// Feed speed below it, m/s.
    pub deep_speed: f32,
}

impl FeedSchedule {
    /// From 0.5 mm above the top face to 2 mm below it (the 1 mm chamfer and the first
    /// millimetre of the bore, where two-point contact begins at a degree of tilt):
    /// 4 mm/s; then 20 mm/s.
    pub const FAST: FeedSchedule = FeedSchedule {
        contact_zone: (-0.5e-3, 2e-3),
        contact_speed: 0.004,
        deep_speed: 0.020,
    };

    /// The feed speed at `depth`, given the free-space speed above the zone.
    pub fn speed(&self, depth: f64, above: f32) -> f32 {
        if depth < self.contact_zone.0 {
            above
        } else if depth <= self.contact_zone.1 {
            self.contact_speed
        } else {
            self.deep_speed
        }
    }

    /// The fastest speed it commands, for the stability check's feed row.
    pub fn max_speed(&self, above: f32) -> f32 {
        above.max(self.contact_speed).max(self.deep_speed)
    }
}

impl InsertionSettings {
    /// The paper's task (20 mm deep, 10 mm/s feed stopping at 20 N) for a peg of
    /// `peg_length` m below the sensor, the sensor `sensor_in_flange`, starting
    /// `approach` m above the hole at `start` (flange pose).
    pub fn paper(
        sensor_in_flange: Isometry3<f64>,
        peg_length: f64,
        approach: f64,
        start: &Isometry3<f64>,
    ) -> Self {
        Self {
            sensor_to_tip: Transform::along_z(-peg_length as f32),
            sensor_in_flange,
            feed: FeedLaw::default(),
            limits: TwistLimits::default(),
            jerk: STREAM_MOTION_JERK,
            cycle: 0.008,
            approach,
            depth: 20e-3,
            jam_time: 1.0,
            jam_progress: 0.1e-3,
            timeout: 10.0,
            contact_force: 0.5,
            supervisor: SupervisorLimits::around(start, 0.1),
            schedule: None,
            search: None,
        }
    }

    /// The tip frame in the flange frame.
    pub fn tip_in_flange(&self) -> Isometry3<f64> {
        let t = &self.sensor_to_tip;
        let tip_in_sensor = Isometry3::from_parts(
            Translation3::from(t.origin.cast::<f64>()),
            UnitQuaternion::from_rotation_matrix(&t.rotation.cast::<f64>()),
        );
        self.sensor_in_flange * tip_in_sensor
    }
}

/// How a trial ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The target depth was reached.
    Success,
    /// No progress for the jam time.
    Jam,
    /// The supervisor stopped the robot.
    Abort(StopReason),
    /// The time ran out while still progressing.
    Timeout,
}

impl Outcome {
    /// A one-word name: `success`, `jam`, `abort` or `timeout`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Success => "success",
            Self::Jam => "jam",
            Self::Abort(_) => "abort",
            Self::Timeout => "timeout",
        }
    }
}

/// What the controller decided this cycle.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// Command this flange pose.
    Move(Isometry3<f64>),
    /// The trial is over; the flange holds where it is.
    Done(Outcome),
}

/// One cycle as the controller saw it, for logs and plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleRecord {
    /// Time since the trial started, s.
    pub time: f64,
    /// The tip wrench the law saw (N, N·m).
    pub tip_wrench: Wrench<Tip>,
    /// The commanded tip twist (m/s, rad/s, tip frame), `[v; ω]`: the jerk limiter's
    /// f64 state, which a `Twist<Tip>` (f32) would round.
    pub twist: [f64; 6],
    /// Commanded depth below the hole's top face along the start axis, m (negative
    /// above it).
    pub depth: f64,
    /// The same for the tip where the robot reports its flange, m.
    pub measured_depth: f64,
}

/// The contact statistics the paper's Table I reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactStats {
    /// Time of the first contact, s.
    pub first_contact: Option<f64>,
    /// Cycles from the first contact on.
    pub cycles: u64,
    /// Sum of |F| and |M| over them.
    pub force_sum: f64,
    /// Sum of |M| over the same cycles, N·m.
    pub torque_sum: f64,
    /// Largest |F| over the trial, N, the sample that tripped a limit included.
    pub peak_force: f64,
    /// Largest |M|, N·m.
    pub peak_torque: f64,
}

impl ContactStats {
    /// Mean |F| over the contact cycles, N (0 before contact).
    pub fn mean_force(&self) -> f64 {
        self.force_sum / self.cycles.max(1) as f64
    }
    /// Mean |M| over the contact cycles, N·m (0 before contact).
    pub fn mean_torque(&self) -> f64 {
        self.torque_sum / self.cycles.max(1) as f64
    }
}

/// The controller of one insertion.
pub struct Insertion {
    settings: InsertionSettings,
    supervisor: Supervisor,
    law: AdmittanceLaw<CELL_CAPACITY>,
    tip_in_flange: Isometry3<f64>,
    start_tip: Isometry3<f64>,
    tip: Isometry3<f64>,
    /// The tip where the robot last reported its flange.
    measured_tip: Isometry3<f64>,
    /// The shaped twist and its rate of change (tip frame, `[v; ω]`): f64 integrator
    /// state, per component.
    twist: [f64; 6],
    accel: [f64; 6],
    time: f64,
    /// The deepest point so far and when the depth last grew by `jam_progress`.
    progress: (f64, f64),
    stats: ContactStats,
    search: Option<Search>,
}

impl Insertion {
    /// A controller at rest with the flange at `flange` (the start pose).
    pub fn new(
        gmr: CellGmr,
        settings: InsertionSettings,
        flange: &Isometry3<f64>,
    ) -> Result<Self, SetupError> {
        let s = &settings;
        if [s.jerk.0, s.jerk.1].iter().any(|j| j.is_nan() || *j <= 0.0) {
            return Err(SetupError::Setting("jerk"));
        }
        for (name, x) in [
            ("cycle", s.cycle),
            ("depth", s.depth),
            ("jam_time", s.jam_time),
            ("timeout", s.timeout),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(SetupError::Setting(name));
            }
        }
        let law =
            AdmittanceLaw::new(gmr, settings.feed, settings.limits).map_err(SetupError::Law)?;
        let tip_in_flange = settings.tip_in_flange();
        let tip = flange * tip_in_flange;
        Ok(Self {
            supervisor: Supervisor::new(settings.supervisor),
            settings,
            law,
            tip_in_flange,
            start_tip: tip,
            tip,
            measured_tip: tip,
            twist: [0.0; 6],
            accel: [0.0; 6],
            time: 0.0,
            progress: (f64::NEG_INFINITY, 0.0),
            stats: ContactStats::default(),
            search: settings.search.map(Search::new),
        })
    }

    /// The settings it runs with.
    pub fn settings(&self) -> &InsertionSettings {
        &self.settings
    }

    /// The contact statistics so far.
    pub fn stats(&self) -> &ContactStats {
        &self.stats
    }

    /// Time since the start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The commanded tip's depth below the hole's top face, along the start axis, m.
    pub fn depth(&self) -> f64 {
        self.depth_of(&self.tip)
    }

    /// The depth of the tip where the robot last reported its flange, m: the depth
    /// success and jams are judged on.
    pub fn measured_depth(&self) -> f64 {
        self.depth_of(&self.measured_tip)
    }

    fn depth_of(&self, tip: &Isometry3<f64>) -> f64 {
        let axis = self.start_tip.rotation * Vector3::z();
        let travel = (self.start_tip.translation.vector - tip.translation.vector).dot(&axis);
        travel - self.settings.approach
    }

    /// The commanded tip pose (world frame).
    pub fn tip(&self) -> Isometry3<f64> {
        self.tip
    }

    /// The flange pose that puts the tip where it is commanded now.
    pub fn flange(&self) -> Isometry3<f64> {
        self.tip * self.tip_in_flange.inverse()
    }

    /// One cycle: the newest sample and the flange pose the robot reports in, the next
    /// setpoint (or the end) out.
    pub fn step(
        &mut self,
        sample: &Result<SensorSample, SensorFault>,
        reported_flange: &Isometry3<f64>,
    ) -> (Step, Option<CycleRecord>) {
        self.measured_tip = reported_flange * self.tip_in_flange;
        match self.try_step(sample) {
            Ok((step, record)) => (step, Some(record)),
            Err(reason) => {
                self.law.reset();
                (Step::Done(Outcome::Abort(reason)), None)
            }
        }
    }

    fn try_step(
        &mut self,
        sample: &Result<SensorSample, SensorFault>,
    ) -> Result<(Step, CycleRecord), StopReason> {
        let sensor = self.supervisor.sample(sample)?;
        let tip_wrench = self.settings.sensor_to_tip.wrench(&sensor);
        // The peaks count the sample that trips the force or torque limit too.
        let s = &mut self.stats;
        s.peak_force = s.peak_force.max(f64::from(tip_wrench.force.norm()));
        s.peak_torque = s.peak_torque.max(f64::from(tip_wrench.torque.norm()));
        self.supervisor
            .load(&tip_wrench.force, &tip_wrench.torque)?;
        let dt = self.settings.cycle;
        if let Some(schedule) = &self.settings.schedule {
            let feed = FeedLaw {
                feed_speed: schedule.speed(self.measured_depth(), self.settings.feed.feed_speed),
                ..self.settings.feed
            };
            self.law
                .set_feed(feed)
                .map_err(|e| StopReason::Law(LawError::FeedSchedule(e)))?;
        }
        let depth = self.measured_depth();
        let searched = self
            .search
            .as_mut()
            .and_then(|s| s.step(self.time, depth, &tip_wrench, dt));
        let target = match searched {
            Some(twist) => {
                self.law.reset(); // it takes over from rest when the tip drops in
                twist
            }
            None => self
                .law
                .step(&tip_wrench, dt as f32)
                .map_err(|e| StopReason::Law(e.into()))?,
        };
        self.shape(&target);
        let v = Vector3::new(self.twist[0], self.twist[1], self.twist[2]);
        let w = Vector3::new(self.twist[3], self.twist[4], self.twist[5]);
        // The twist is the tip's, in its own frame: move the tip by it.
        let next_tip = Isometry3::from_parts(
            Translation3::from(self.tip.translation.vector + self.tip.rotation * v * dt),
            self.tip.rotation * UnitQuaternion::from_scaled_axis(w * dt),
        );
        let next_flange = next_tip * self.tip_in_flange.inverse();
        self.supervisor.setpoint(&next_flange)?;
        self.tip = next_tip;
        self.time += dt;
        self.count_contact(&tip_wrench.force, &tip_wrench.torque);
        let record = CycleRecord {
            time: self.time,
            tip_wrench,
            twist: self.twist,
            depth: self.depth(),
            measured_depth: self.measured_depth(),
        };
        Ok((
            self.judge(record.measured_depth)
                .map_or(Step::Move(next_flange), Step::Done),
            record,
        ))
    }

    /// Jerk-limited tracking of the law's twist, per component. The rate of change
    /// moves by at most `j·dt` a cycle towards the one that closes the gap without
    /// overshoot: the gap left once the present rate has been ramped down to zero
    /// (`gap − a·|a|/2j`) is closed no faster than `√(2·j·|gap|)` nor than the law's
    /// acceleration limit.
    fn shape(&mut self, target: &Twist<Tip>) {
        let target = target.to_array(); // per component, into the f64 state
        let dt = self.settings.cycle;
        let l = &self.settings.limits;
        for (i, target) in target.into_iter().enumerate() {
            let (jerk, accel) = if i < 3 {
                (self.settings.jerk.0, f64::from(l.linear_accel))
            } else {
                (self.settings.jerk.1, f64::from(l.angular_accel))
            };
            let (a, gap) = (self.accel[i], f64::from(target) - self.twist[i]);
            let a = if gap.abs() <= jerk * dt * dt && a.abs() <= jerk * dt {
                gap / dt // close enough to land on the target this cycle
            } else {
                let residual = gap - a * a.abs() / (2.0 * jerk);
                let wanted = residual.signum() * accel.min((2.0 * jerk * residual.abs()).sqrt());
                a + (wanted - a).clamp(-jerk * dt, jerk * dt)
            };
            self.accel[i] = a;
            self.twist[i] += a * dt;
        }
    }

    fn count_contact(&mut self, force: &Vector3<f32>, torque: &Vector3<f32>) {
        let (f, m) = (f64::from(force.norm()), f64::from(torque.norm()));
        let s = &mut self.stats;
        if s.first_contact.is_none() && f > f64::from(self.settings.contact_force) {
            s.first_contact = Some(self.time);
        }
        if s.first_contact.is_some() {
            s.cycles += 1;
            s.force_sum += f;
            s.torque_sum += m;
        }
    }

    fn judge(&mut self, depth: f64) -> Option<Outcome> {
        let s = &self.settings;
        if depth >= s.depth {
            return Some(Outcome::Success);
        }
        let searching = self.search.as_ref().is_some_and(Search::is_searching);
        if depth > self.progress.0 + s.jam_progress || searching {
            self.progress = (depth, self.time);
        } else if self.time - self.progress.1 > s.jam_time {
            return Some(Outcome::Jam);
        }
        if self.time >= s.timeout {
            return Some(Outcome::Timeout);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SMatrix;
    use shared::gmr::JointGaussian;

    fn feed_only() -> CellGmr {
        let g = JointGaussian::constant_admittance(&SMatrix::<f64, 4, 6>::zeros());
        CellGmr::compile(&[g]).expect("a valid model")
    }

    fn insertion(f: impl FnOnce(&mut InsertionSettings)) -> Insertion {
        let start = Isometry3::identity();
        let mut s = InsertionSettings::paper(Isometry3::identity(), 0.06, 2e-3, &start);
        f(&mut s);
        Insertion::new(feed_only(), s, &start).expect("valid settings")
    }

    /// A robot that is where it was last commanded.
    fn ideal(
        c: &mut Insertion,
        sample: &Result<SensorSample, SensorFault>,
    ) -> (Step, Option<CycleRecord>) {
        let reported = c.flange();
        c.step(sample, &reported)
    }

    fn free() -> Result<SensorSample, SensorFault> {
        Ok(SensorSample {
            wrench: Wrench::zero(),
            age_us: 500,
            status: 0,
        })
    }

    #[test]
    fn the_feed_ramps_within_the_jerk_and_acceleration_limits_without_overshoot() {
        let mut c = insertion(|_| {});
        let (dt, jerk, accel) = (0.008, 5.0, 0.5);
        let (mut v, mut a) = (0.0f64, 0.0f64);
        for _ in 0..60 {
            let (step, record) = ideal(&mut c, &free());
            assert!(matches!(step, Step::Move(_)));
            let v_new = record.expect("a record").twist[2];
            let a_new = (v_new - v) / dt;
            assert!(a_new.abs() <= accel + 1e-9, "acceleration {a_new}");
            assert!(
                (a_new - a).abs() <= jerk * dt + 1e-9,
                "jerk {}",
                (a_new - a) / dt
            );
            // Discrete braking lands within one cycle's jerk step of the target.
            assert!(
                v_new >= -0.010 - jerk * dt * dt,
                "overshoot past the feed: {v_new}"
            );
            (v, a) = (v_new, a_new);
        }
        assert!((v + 0.010).abs() < 1e-6, "at the feed speed: {v}");
        // The tip moved down its own z (the peg's axis) by the integral of the twist.
        assert!(c.depth() > -2e-3 + 0.3e-3);
    }

    #[test]
    fn depth_decides_success_and_a_stall_decides_jam() {
        let mut c = insertion(|s| s.depth = 1e-3);
        let outcome = loop {
            if let (Step::Done(o), _) = ideal(&mut c, &free()) {
                break o;
            }
            assert!(c.time() < 1.0, "3 mm at 10 mm/s");
        };
        assert_eq!(outcome, Outcome::Success);
        assert!(c.depth() >= 1e-3);
        // Pushing at 25 N stops the feed: no progress, a jam after the jam time.
        let mut c = insertion(|s| s.jam_time = 0.5);
        let pushed = Ok(SensorSample {
            wrench: Wrench::from_array([0.0, 0.0, 25.0, 0.0, 0.0, 0.0]),
            age_us: 500,
            status: 0,
        });
        let outcome = loop {
            if let (Step::Done(o), _) = ideal(&mut c, &pushed) {
                break o;
            }
            assert!(c.time() < 2.0);
        };
        assert_eq!(outcome, Outcome::Jam);
        assert!(c.time() > 0.5 && c.time() < 0.6, "{}", c.time());
    }

    #[test]
    fn success_is_judged_where_the_robot_is_not_where_it_was_commanded() {
        // A robot that reports its start pose whatever it is told (a stalled arm): the
        // commanded depth runs past the target, the trial jams instead of succeeding.
        let start = Isometry3::identity();
        let mut c = insertion(|s| {
            s.depth = 1e-3;
            s.jam_time = 0.5;
        });
        let outcome = loop {
            if let (Step::Done(o), _) = c.step(&free(), &start) {
                break o;
            }
            assert!(c.time() < 2.0);
        };
        assert_eq!(outcome, Outcome::Jam);
        assert!(c.depth() > 1e-3, "commanded {}", c.depth());
        assert!(
            (c.measured_depth() + 2e-3).abs() < 1e-12,
            "{}",
            c.measured_depth()
        );
    }

    #[test]
    fn the_sample_that_trips_the_force_limit_is_in_the_peak() {
        let mut c = insertion(|_| {});
        let hit = Ok(SensorSample {
            wrench: Wrench::from_array([3.0, 0.0, 65.0, 0.0, 0.0, 0.0]),
            age_us: 500,
            status: 0,
        });
        let (step, _) = ideal(&mut c, &hit);
        assert!(matches!(step, Step::Done(Outcome::Abort(_))), "{step:?}");
        let expected = (3.0f64 * 3.0 + 65.0 * 65.0).sqrt();
        assert!(
            (c.stats().peak_force - expected).abs() < 1e-4,
            "{:?}",
            c.stats()
        );
    }
}
