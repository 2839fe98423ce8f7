//! Insertion trials in the virtual cell: the insertion controller (`host::controller`,
//! the code `pegctl run` runs) drives the virtual FANUC over loopback UDP in lock-step
//! and reads the virtual Mini45 through the CAN driver on an in-process bus; the
//! physics follows the flange (the `j519` profile), or, on the `paper` profile, the
//! physics' own arm under a torque-level velocity PI takes the controller's setpoints
//! every 1 ms (`crate::cell::robot`). One trial per call, reproducible from its inputs.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use host::controller::{
    Insertion, InsertionSettings, PollOnDemand, SampleSource, SensorFault, SensorSample,
    TrialReport, run_trial, run_trial_on,
};
use host::stream_motion::{Client, ClientConfig, LinkStats, RobotFault};
use nalgebra::{Isometry3, Translation3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use shared::ati::{Session, SessionError};
use shared::gmr::CellGmr;

use crate::cell::misalignment::{Misalignment, MisalignmentDraw};
use crate::cell::physics::sim::CellConfig;
use crate::cell::robot::{ProfileError, RobotProfile};
use crate::cell::wiring::{ArmLink, Layout, PhysicsHook, SharedLoad, TipTwist};
use crate::devices::virtual_fanuc::{Clock, Server, Stats, VirtualFanuc};
use crate::devices::virtual_mini45::{
    LoopbackBus, Mini45Config, NoBusError, SimClock, VirtualMini45,
};

/// The sensor origin's distance from the flange along the tool axis, m.
pub const SENSOR_OFFSET: f64 = 0.03;
/// The tip's height above the hole's top face at the start, m.
pub const APPROACH: f64 = 2e-3;

/// A trial's result with what the physics and the robot saw.
#[derive(Clone, Debug)]
pub struct CellTrial {
    /// Where it started.
    pub start: Misalignment,
    pub report: TrialReport,
    /// The true depth of the tip below the top face at the end, m.
    pub true_depth: f64,
    /// Motion commands the virtual FANUC received.
    pub robot_commands: u64,
    /// The client's link counters at the end (foreign and malformed datagrams included).
    pub link: LinkStats,
    /// The virtual FANUC's counters at the end (or when its link was lost).
    pub robot: Stats,
}

/// Sensor samples as the controller receives them: `(cycle, sample) → sample`.
pub type SampleFilter =
    Box<dyn FnMut(u64, Result<SensorSample, SensorFault>) -> Result<SensorSample, SensorFault>>;

/// Faults to inject into a trial (none by default).
#[derive(Default)]
pub struct Injection {
    /// Changes what the controller receives from the sensor.
    pub sensor: Option<SampleFilter>,
    /// The virtual FANUC goes away (its socket closes) before this cycle's sample.
    pub link_lost_at: Option<u64>,
    /// Called once both ends are bound, with the client's and the robot's addresses.
    pub on_bind: Option<Box<dyn FnOnce(SocketAddr, SocketAddr)>>,
    /// An extra tip angular velocity added to the controller's each cycle (analysis
    /// only, e.g. `crate::experiment::tilt`'s oracle; on the `paper` profile's arm link, ignored on
    /// `j519`).
    pub tip_twist: Option<TipTwist>,
}

/// The controller's sensor with the injected faults applied.
struct Injected<S> {
    inner: S,
    cycle: u64,
    injection: Injection,
    server: Option<Server>,
    robot_stats: Stats,
}

impl<S: SampleSource> SampleSource for Injected<S> {
    fn newest(&mut self) -> Result<SensorSample, SensorFault> {
        if self.injection.link_lost_at == Some(self.cycle)
            && let Some(server) = self.server.take()
        {
            self.robot_stats = server.robot().stats();
            drop(server);
        }
        let sample = self.inner.newest();
        let k = self.cycle;
        self.cycle += 1;
        match self.injection.sensor.as_mut() {
            Some(filter) => filter(k, sample),
            None => sample,
        }
    }
}

/// Why the virtual cell did not get to run a trial.
#[derive(Debug)]
pub enum CellError {
    /// A loopback socket of the robot link failed.
    Io(std::io::Error),
    /// The virtual Mini45's calibration matrix is singular.
    SingularCalibration,
    /// The virtual Mini45 did not open.
    Sensor(SessionError<NoBusError>),
    /// The virtual Mini45 gave no bias at rest.
    Bias(SessionError<NoBusError>),
    /// The virtual FANUC gave no limit tables.
    LimitTables(RobotFault),
    /// The robot profile cannot run.
    Profile(ProfileError),
}

impl std::fmt::Display for CellError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Io(e) => write!(f, "robot link: {e}"),
            Self::SingularCalibration => f.write_str("virtual Mini45: singular calibration"),
            Self::Sensor(e) => write!(f, "virtual Mini45: {e}"),
            Self::Bias(e) => write!(f, "bias: {e}"),
            Self::LimitTables(e) => write!(f, "limit tables: {e}"),
            Self::Profile(e) => write!(f, "robot profile: {e}"),
        }
    }
}

impl std::error::Error for CellError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io(e) => Some(e),
            Self::SingularCalibration => None,
            Self::Sensor(e) | Self::Bias(e) => Some(e),
            Self::LimitTables(e) => Some(e),
            Self::Profile(e) => Some(e),
        }
    }
}

impl From<std::io::Error> for CellError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

/// Runs one insertion with `gmr` in the physics `physics` on the robot `profile`, from
/// `start`. The profile sets the physics' drive (and, for `j519`, its servo: see
/// [`RobotProfile::apply`]); the chain (`physics.joint`) is the caller's
/// ([`RobotProfile::physics`] gives the profile's stiff default). `adjust` changes the
/// paper's task settings (feed law, limits, search) before the run (the cycle and the
/// jerk limits are the profile's); `injection` injects faults (`link_lost_at` only where there is a link,
/// `j519`).
pub fn run(
    gmr: &CellGmr,
    physics: CellConfig,
    profile: RobotProfile,
    start: &Misalignment,
    adjust: impl FnOnce(&mut InsertionSettings),
    log: Option<&Path>,
    injection: Injection,
) -> Result<CellTrial, CellError> {
    profile.check().map_err(CellError::Profile)?;
    let physics = profile.apply(physics);
    // Both profiles start from the virtual FANUC's home pose, so they share one layout.
    let fanuc = profile.fanuc();
    let robot = VirtualFanuc::new(fanuc.unwrap_or_default());
    let home = robot.flange();
    let sensor_in_flange = Layout::sensor_on_flange(SENSOR_OFFSET);
    let length = physics.geometry.peg_length;
    let tip_home = home * sensor_in_flange * Translation3::new(0.0, 0.0, -length);
    let layout = Layout {
        hole_in_world: tip_home * start.tip_in_hole(APPROACH).inverse(),
        sensor_in_flange,
    };
    let cycle = profile.cycle();
    let mut hook = PhysicsHook::new(physics, layout, &home, cycle);
    hook.settle(0.2);
    let cell = hook.cell();
    let session = open_sensor(hook.load(), physics.gauge_noise_counts, start)?;
    let mut settings = InsertionSettings::paper(sensor_in_flange, length, APPROACH, &home);
    adjust(&mut settings);
    settings.cycle = cycle;
    settings.jerk = profile.jerk();
    let controller = |flange: &Isometry3<f64>| Insertion::new(gmr.clone(), settings, flange);
    let mut injection = injection;
    let (report, robot_commands, link, robot) = match fanuc {
        None => {
            let mut arm = ArmLink::new(&hook, cycle);
            if let Some(twist) = injection.tip_twist.take() {
                arm = arm.with_tip_twist(twist);
            }
            if let Some(on_bind) = injection.on_bind.take() {
                let none = SocketAddr::from(([127, 0, 0, 1], 0));
                on_bind(none, none);
            }
            let mut sensor = Injected {
                inner: PollOnDemand::new(session),
                cycle: 0,
                injection,
                server: None,
                robot_stats: Stats::default(),
            };
            let report = run_trial_on(&mut arm, &mut sensor, controller, "insertion", log);
            let stats = Stats {
                statuses: u64::from(arm.cycles()),
                commands: arm.commands(),
                ..Stats::default()
            };
            (report, arm.commands(), LinkStats::default(), stats)
        }
        Some(fanuc) => {
            let mut robot = robot;
            robot.set_hook(move |c| hook.on_cycle(c));
            let server = Server::spawn(
                SocketAddr::from(([127, 0, 0, 1], 0)),
                Clock::LOCK_STEP,
                robot,
            )?;
            let server_addr = server.local_addr();
            let mut client = Client::bind(ClientConfig {
                robot: server_addr,
                local: SocketAddr::from(([127, 0, 0, 1], 0)),
                cycle: fanuc.cycle,
                // The client's mirror of the buffer must agree with the controller's.
                start_depth: fanuc.start_depth,
                // Lock-step: a status comes when the physics has run the cycle, which on
                // a loaded machine can take longer than a real cycle.
                status_timeout: Duration::from_secs(2),
                ..ClientConfig::default()
            })?;
            if let Some(on_bind) = injection.on_bind.take() {
                on_bind(client.local_addr()?, server_addr);
            }
            client.fetch_limits().map_err(CellError::LimitTables)?;
            let mut sensor = Injected {
                inner: PollOnDemand::new(session),
                cycle: 0,
                injection,
                server: Some(server),
                robot_stats: Stats::default(),
            };
            let report = run_trial(&mut client, &mut sensor, controller, "insertion", log);
            let robot = match sensor.server.take() {
                Some(server) => server.robot().stats(),
                None => sensor.robot_stats,
            };
            (report, robot.commands, client.stats(), robot)
        }
    };
    let true_depth = cell
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insertion_depth();
    Ok(CellTrial {
        start: *start,
        report,
        true_depth,
        robot_commands,
        link,
        robot,
    })
}

/// The virtual Mini45 on an in-process bus reading `load` with gauge noise of σ
/// `noise_counts`, opened and biased through the driver (`shared::ati::Session`) as on
/// a cell. The noise is seeded by the start, so every controller tried from one start
/// meets the same noise (the rows of a table stay paired).
fn open_sensor(
    load: SharedLoad,
    noise_counts: f64,
    start: &Misalignment,
) -> Result<Session<LoopbackBus, SimClock>, CellError> {
    let clock = SimClock::default();
    let bits = start.offset.iter().chain(&start.tilt);
    let seed = bits.fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3)
    });
    let config = Mini45Config {
        noise_counts,
        seed,
        ..Mini45Config::default()
    };
    let base_id = config.base_id;
    let sensor =
        VirtualMini45::new(config, Box::new(load)).ok_or(CellError::SingularCalibration)?;
    let bus = LoopbackBus::new(sensor, clock.clone());
    let mut session = Session::open(bus, clock, base_id, 2_000).map_err(CellError::Sensor)?;
    session.take_bias(32).map_err(CellError::Bias)?;
    Ok(session)
}

/// The misalignment of trial `index` of a condition seeded `seed`, drawn by `draw`
/// (per axis: the same starts as before the draw could be chosen).
pub fn misalignment(
    seed: u64,
    index: u64,
    offset: f64,
    tilt: f64,
    draw: MisalignmentDraw,
) -> Misalignment {
    let mut rng = StdRng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(index));
    Misalignment::draw_with(draw, offset, tilt, &mut rng)
}

impl CellTrial {
    /// Whether the peg is really in: the controller ended in success and the physics'
    /// true depth is at least `depth` m.
    pub fn inserted(&self, depth: f64) -> bool {
        self.report.outcome == host::controller::Outcome::Success && self.true_depth >= depth
    }

    /// The depth the controller judged on (the robot's reported pose) less the true
    /// depth at the end, m.
    pub fn depth_gap(&self) -> f64 {
        self.report.measured_depth - self.true_depth
    }
}

/// The Wilson score interval at 95 % (z = 1.96) of `successes` in `trials`, as
/// fractions: `(p + z²/2n ± z √(p(1−p)/n + z²/4n²)) / (1 + z²/n)`. Unlike the normal
/// approximation it stays inside [0, 1] and is not empty at 0 or n successes.
pub fn wilson_interval(successes: usize, trials: usize) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let (n, z) = (trials as f64, 1.96);
    let p = successes as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// One row of a Table I-style report: how a controller did over a set of trials.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    pub trials: usize,
    /// Trials the peg is really in ([`CellTrial::inserted`]): the controller's success
    /// with the true depth from the physics at least the success depth.
    pub successes: usize,
    /// Trials the controller itself ended in success (on the robot's reported depth).
    pub controller_successes: usize,
    /// The largest reported-minus-true depth over the controller's successes, m.
    pub depth_gap: f64,
    /// The smallest true depth over the controller's successes, m (`NaN` with none).
    pub least_true_depth: f64,
    /// Starts whose radial offset is within the capture range.
    pub starts_in_capture: usize,
    /// Mean trial time of the successes, s.
    pub cycle_time: f64,
    /// Mean over the successes of each trial's mean contact |F| (N) and |M| (N·m).
    pub contact_force: f64,
    pub contact_torque: f64,
    /// Largest |F| in any trial, N.
    pub peak_force: f64,
    /// How the others ended: "jam", "timeout", "abort: <reason kind>", "short (true
    /// depth)" (the controller's success with the peg not truly at depth), with counts.
    pub failures: std::collections::BTreeMap<String, usize>,
}

/// The failure a controller's success with the peg short of the success depth counts as.
pub const SHORT: &str = "short (true depth)";

impl Summary {
    /// Summarises `trials`, judging success on the true depth against `depth` m and
    /// counting the starts within `capture` m radial.
    pub fn of(trials: &[CellTrial], depth: f64, capture: f64) -> Self {
        let mut s = Summary {
            trials: trials.len(),
            least_true_depth: f64::NAN,
            ..Summary::default()
        };
        for t in trials {
            let r = &t.report;
            s.peak_force = s.peak_force.max(r.contact.peak_force);
            s.starts_in_capture += usize::from(t.start.radial() <= capture);
            if r.outcome == host::controller::Outcome::Success {
                s.controller_successes += 1;
                s.depth_gap = s.depth_gap.max(t.depth_gap());
                s.least_true_depth = s.least_true_depth.min(t.true_depth);
            }
            if t.inserted(depth) {
                s.successes += 1;
                s.cycle_time += r.duration;
                s.contact_force += r.contact.mean_force();
                s.contact_torque += r.contact.mean_torque();
                continue;
            }
            let key = match &r.outcome {
                host::controller::Outcome::Success => SHORT.to_string(),
                host::controller::Outcome::Abort(reason) => format!("abort ({})", reason.kind()),
                o => o.name().to_string(),
            };
            *s.failures.entry(key).or_default() += 1;
        }
        let n = s.successes.max(1) as f64;
        s.cycle_time /= n;
        s.contact_force /= n;
        s.contact_torque /= n;
        s
    }

    /// The share of starts within the capture range, %.
    pub fn capture_rate(&self) -> f64 {
        100.0 * self.starts_in_capture as f64 / self.trials.max(1) as f64
    }

    /// The controller's own success rate (the robot's reported depth), %.
    pub fn controller_rate(&self) -> f64 {
        100.0 * self.controller_successes as f64 / self.trials.max(1) as f64
    }

    /// Success rate, %.
    pub fn success_rate(&self) -> f64 {
        100.0 * self.successes as f64 / self.trials.max(1) as f64
    }

    /// The success rate's 95 % interval, % ([`wilson_interval`]).
    pub fn success_interval(&self) -> (f64, f64) {
        let (lo, hi) = wilson_interval(self.successes, self.trials);
        (100.0 * lo, 100.0 * hi)
    }

    /// The failures as one short phrase ("3 jam, 1 abort (force)").
    pub fn failure_text(&self) -> String {
        if self.failures.is_empty() {
            return "–".into();
        }
        self.failures
            .iter()
            .map(|(k, n)| format!("{n} {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[cfg(test)]
mod interval_tests {
    use super::wilson_interval;

    #[test]
    fn the_wilson_interval_matches_hand_computed_values() {
        // 12 of 25: centre (0.48 + 1.96²/50)/(1 + 1.96²/25) = 0.48266, half-width
        // 1.96 √(0.48·0.52/25 + 1.96²/2500)/(1.15366) = 0.18236.
        let (lo, hi) = wilson_interval(12, 25);
        assert!(
            (lo - 0.30030).abs() < 1e-4 && (hi - 0.66502).abs() < 1e-4,
            "{lo} {hi}"
        );
        // 0 and n: one-sided, z²/(n + z²) = 3.8416/28.8416 = 0.13320 wide.
        let (lo, hi) = wilson_interval(0, 25);
        assert!(lo == 0.0 && (hi - 0.13320).abs() < 1e-4, "{hi}");
        let (lo, hi) = wilson_interval(25, 25);
        assert!((lo - 0.86680).abs() < 1e-4 && hi == 1.0, "{lo}");
        assert_eq!(wilson_interval(0, 0), (0.0, 1.0));
    }
}
