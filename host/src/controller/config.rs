//! `pegctl run`'s cell configuration: one TOML file (`host/examples/cell.toml`,
//! docs/controller.md) in the units a cell engineer reads off the teach pendant and the
//! drawings: mm, degrees, seconds, N. Every table and key is required unless said
//! otherwise, unknown keys are refused, and every value is checked before anything
//! connects; [`RunConfig::insertion_settings`] converts to SI for the controller.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use shared::admittance::{FeedLaw, TwistLimits};
use shared::frames::Transform;

use super::insertion::{FeedSchedule, InsertionSettings};
use super::realtime::RealtimeSettings;
use super::search::SearchSettings;
use super::supervisor::{StartPose, SupervisorLimits};
use crate::check::report::StabilitySettings;
use crate::config_file::{self, Checks, ConfigFileError};
use crate::stream_motion::ClientConfig;
use crate::stream_motion::rules::BUFFER_CAPACITY;

/// A pose as FANUC writes it: x, y, z in mm, then w, p, r in degrees, fixed axes
/// (`R = R_z(r)·R_y(p)·R_x(w)`, as `stream_motion::wire::pose_from_wire`).
pub type PoseMmDeg = [f64; 6];

/// The whole file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// `[robot]`: the FANUC controller's Stream Motion end.
    pub robot: RobotConfig,
    /// `[sensor]`: the Mini45 on SocketCAN.
    pub sensor: SensorConfig,
    /// `[tool]`: where the sensor and the peg tip are.
    pub tool: ToolConfig,
    /// `[model]`: the learned admittance.
    pub model: ModelConfig,
    /// `[task]`: the insertion.
    pub task: TaskConfig,
    /// `[feed]`: the feed law.
    pub feed: FeedConfig,
    /// `[limits]`: the tip twist's speed, acceleration and jerk.
    pub limits: MotionLimits,
    /// `[supervisor]`: what stops the robot.
    pub supervisor: SupervisorConfig,
    /// `[trial]`: how a trial ends besides success and abort.
    pub trial: TrialConfig,
    /// `[log]`: where trial logs go.
    pub log: LogConfig,
    /// The loop model Theorem 1 is checked against; optional (`pegctl model report`'s
    /// defaults).
    #[serde(default)]
    pub stability: Option<StabilityConfig>,
    /// `[delay]`: the robot loop the delay-aware check models; optional (the J519
    /// preset at `robot.cycle_ms`: `crate::check::loop_settings::LoopSettings::j519`).
    #[serde(default)]
    pub delay: Option<crate::check::loop_settings::LoopSettings>,
    /// `[schedule]`: a feed speed by depth instead of `[feed]`'s one speed (beyond the
    /// paper); optional, off.
    #[serde(default)]
    pub schedule: Option<ScheduleConfig>,
    /// `[search]`: a spiral search when the feed stalls on the top face (beyond the
    /// paper); optional, off.
    #[serde(default)]
    pub search: Option<SearchConfig>,
    /// `[realtime]`: the loops' scheduling; optional (`RealtimeSettings::default`).
    #[serde(default)]
    pub realtime: Option<RealtimeConfig>,
    /// `[identify]`: how `pegctl identify` presses and steps; optional (only that
    /// command needs it).
    #[serde(default)]
    pub identify: Option<IdentifyConfig>,
}

/// `[identify]`: `pegctl identify`'s press on the top face and its step
/// (`crate::identify`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifyConfig {
    /// Where to press, from the start pose in the start tip's x and y, mm: on the top
    /// face, clear of the hole and its chamfer.
    pub press_offset_mm: [f64; 2],
    /// The slow press starts this far above where the face should be, mm.
    pub press_from_mm: f64,
    /// The press's speed, mm/s.
    pub press_speed_mm_s: f64,
    /// The press gives up this far below where the face should be, mm.
    pub max_overtravel_mm: f64,
    /// The press stops at this axial force, N.
    pub force_limit_n: f64,
    /// The step unloads about this much, N.
    pub step_force_n: f64,
    /// Held before and after the step, s.
    pub dwell_s: f64,
}

/// `[realtime]`: `SCHED_FIFO` for the control loop and the poller, memory locked, CPU
/// pinning (`host::controller::realtime`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// The control loop's `SCHED_FIFO` priority, 1–98 (the poller's is one more); 0:
    /// normal scheduling.
    pub priority: i32,
    /// Lock the process's memory (`mlockall`).
    pub lock_memory: bool,
    /// Pin the control loop to this CPU; optional.
    #[serde(default)]
    pub control_cpu: Option<usize>,
    /// Pin the poller to this CPU; optional.
    #[serde(default)]
    pub poller_cpu: Option<usize>,
}

/// `[schedule]`: slow through the chamfer and the bore's entrance, fast below
/// (`FeedSchedule`); `[feed]`'s speed above it and its stop force throughout.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Depths below the top face between which the peg goes slowly, `[from, to]` mm
    /// (negative: above the face).
    pub contact_zone_mm: [f64; 2],
    /// Feed speed in the zone, mm/s.
    pub contact_speed_mm_s: f64,
    /// Feed speed below it, mm/s.
    pub deep_speed_mm_s: f64,
}

/// `[search]`: the spiral search (`SearchSettings`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchConfig {
    /// Search only while the depth is below this, mm.
    pub max_depth_mm: f64,
    /// The feed has stalled: axial force above this, N ...
    pub stall_force_n: f64,
    /// ... with lateral force below this, N ...
    pub flat_force_n: f64,
    /// ... for this long, s.
    pub stall_time_s: f64,
    /// Axial force held while searching, N.
    pub search_force_n: f64,
    /// Axial speed per newton of force error while searching, mm/s per N.
    pub force_gain_mm_s_per_n: f64,
    /// Radial step per turn of the spiral, mm.
    pub pitch_mm: f64,
    /// Speed along the spiral, mm/s.
    pub speed_mm_s: f64,
    /// The search gives up beyond this radius, mm.
    pub max_radius_mm: f64,
    /// The tip has dropped in when the depth has grown this much since the search
    /// began, mm.
    pub drop_mm: f64,
}

/// `[robot]`: the FANUC controller's Stream Motion end.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The controller's address and Stream Motion port, `"192.168.0.10:60015"`.
    pub address: SocketAddr,
    /// Local address to bind; optional, `"0.0.0.0:0"`.
    #[serde(default = "any_local")]
    pub local: SocketAddr,
    /// Interpolation cycle (`$STMO.$COM_INT`), ms.
    pub cycle_ms: f64,
    /// Commands queued before motion starts (`$STMO.$START_MOVE`).
    pub start_depth: usize,
    /// A status later than this after the previous one is a fault, ms; optional, three
    /// cycles.
    #[serde(default)]
    pub status_timeout_ms: Option<f64>,
}

fn any_local() -> SocketAddr {
    SocketAddr::from(([0, 0, 0, 0], 0))
}

/// `[sensor]`: the Mini45 on SocketCAN.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// SocketCAN interface, `"can0"`.
    pub interface: String,
    /// The sensor board's CAN base identifier (`0x20` from the factory).
    pub base_id: u8,
    /// Deadline for each answer, µs.
    pub timeout_us: u64,
    /// A bias file from `pegctl sensor bias`; optional: without it the bias is taken at
    /// rest before the first trial.
    #[serde(default)]
    pub bias_file: Option<PathBuf>,
    /// Polls averaged when the bias is taken here; optional, 200.
    #[serde(default = "default_bias_samples")]
    pub bias_samples: usize,
    /// The poller's period, µs; optional, 1000 (the Mini45 at 1 kHz). Longer only where
    /// the bus or the machine cannot keep 1 kHz (an emulated test machine).
    #[serde(default)]
    pub poll_period_us: Option<u64>,
}

fn default_bias_samples() -> usize {
    200
}

/// `[tool]`: where the sensor and the peg tip are.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolConfig {
    /// The sensor frame in the flange frame.
    pub sensor_in_flange: PoseMmDeg,
    /// The peg tip in the sensor frame.
    pub tip_in_sensor: PoseMmDeg,
}

/// `[model]`: the learned admittance.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// The model file (`pegctl learn fit`, `teach`).
    pub path: PathBuf,
    /// Run a model Theorem 1 does not show stable. Must be written out: `false`.
    pub allow_unstable: bool,
}

/// `[task]`: the insertion.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Tip to the hole's top face at the start pose, along the peg axis, mm.
    pub approach_mm: f64,
    /// Depth below the top face that ends the trial in success, mm.
    pub depth_mm: f64,
    /// Where the flange must be when a trial starts (world frame, FANUC x, y, z mm, w,
    /// p, r deg); absent: wherever the robot is.
    #[serde(default)]
    pub start_pose_mm_deg: Option<PoseMmDeg>,
    /// How far from it the reported flange may be, mm (default
    /// [`DEFAULT_START_TOLERANCE`]).
    #[serde(default)]
    pub start_tolerance_mm: Option<f64>,
    /// How far it may be rotated from it, degrees (default [`DEFAULT_START_TOLERANCE`]).
    #[serde(default)]
    pub start_tolerance_deg: Option<f64>,
}

/// The start pose's default tolerances, mm and degrees: the paper's largest
/// misalignments (Table I (d), ±2 mm, ±3°); a start farther off than that is not an
/// insertion this controller was shown to do.
pub const DEFAULT_START_TOLERANCE: (f64, f64) = (2.0, 3.0);

/// `[feed]`: the feed law `v_z = max{0, v (1 − F_z / F_stop)}`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedConfig {
    /// Feed speed `v` with no contact force, mm/s.
    pub speed_mm_s: f64,
    /// Tip force `F_stop` at which the feed stops, N.
    pub stop_force_n: f64,
}

/// `[limits]`: the tip twist's speed, acceleration and jerk.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionLimits {
    /// Largest linear tip speed, mm/s.
    pub linear_speed_mm_s: f64,
    /// Largest angular tip speed, deg/s.
    pub angular_speed_deg_s: f64,
    /// Largest linear tip acceleration, mm/s².
    pub linear_accel_mm_s2: f64,
    /// Largest angular tip acceleration, deg/s².
    pub angular_accel_deg_s2: f64,
    /// Largest linear tip jerk, mm/s³.
    pub linear_jerk_mm_s3: f64,
    /// Largest angular tip jerk, deg/s³.
    pub angular_jerk_deg_s3: f64,
}

/// `[supervisor]`: what stops the robot.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Largest tip force magnitude, N.
    pub max_force_n: f64,
    /// Largest tip torque magnitude, N·m.
    pub max_torque_nm: f64,
    /// Oldest usable sensor sample, ms.
    pub max_sample_age_ms: f64,
    /// The box the flange must stay in (robot world frame), lower corner, mm.
    pub workspace_min_mm: [f64; 3],
    /// Upper corner, mm.
    pub workspace_max_mm: [f64; 3],
}

/// `[trial]`: how a trial ends besides success and abort.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialConfig {
    /// A jam: the depth has not grown by `jam_progress_mm` in `jam_time_s`.
    pub jam_time_s: f64,
    /// The depth progress that `jam_time_s` must see, mm.
    pub jam_progress_mm: f64,
    /// A timeout: the trial is still progressing after this long, s.
    pub timeout_s: f64,
    /// A tip force above this marks contact (contact statistics only), N.
    pub contact_force_n: f64,
}

/// `[log]`: where trial logs go (`trial-<n>.log`, the demonstration log format).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogConfig {
    /// Directory of the trial logs (relative to the configuration file's directory).
    pub dir: PathBuf,
}

/// `[stability]`: the loop model for Theorem 1 (see `pegctl model report --help`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StabilityConfig {
    /// Environment damping on the linear axes, N·s/m.
    pub kd_linear: f64,
    /// Environment damping on the rotational axes, N·m·s/rad.
    pub kd_angular: f64,
    /// Position gain `K_I` on every axis.
    pub ki: f64,
    /// Largest preload `|b^i|` taken as zero, m/s or rad/s.
    pub preload_tolerance: f64,
}

/// A pose in FANUC units to an isometry (m, rad).
pub fn pose_from_mm_deg(p: &PoseMmDeg) -> Isometry3<f64> {
    let rotation =
        Rotation3::from_euler_angles(p[3].to_radians(), p[4].to_radians(), p[5].to_radians());
    Isometry3::from_parts(
        Translation3::new(p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// The longest cycle or status timeout accepted, ms: the controller turns them into
/// `Duration`s, which a value like `1e300` would overflow (a panic, found by fuzzing).
const MAX_PERIOD_MS: f64 = 60_000.0;

impl RunConfig {
    /// Reads and checks a configuration file; relative paths in it (model, bias file,
    /// log directory) are taken from the file's own directory.
    pub fn load(path: &Path) -> Result<Self, ConfigFileError> {
        let text = config_file::read(path)?;
        let base = path.parent().unwrap_or(Path::new(""));
        Self::parse(&text, base, &path.display().to_string())
    }

    /// Parses and checks configuration text; `base` resolves relative paths, `name`
    /// labels errors.
    pub fn parse(text: &str, base: &Path, name: &str) -> Result<Self, ConfigFileError> {
        let mut config: RunConfig = config_file::parse(text, name)?;
        config.problems().finish(name)?;
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        resolve(&mut config.model.path);
        resolve(&mut config.log.dir);
        if let Some(bias) = config.sensor.bias_file.as_mut() {
            resolve(bias);
        }
        Ok(config)
    }

    /// Every value that parses but cannot be used.
    fn problems(&self) -> Checks {
        let mut c = Checks::default();
        let r = &self.robot;
        c.positive("robot.cycle_ms", r.cycle_ms);
        c.at_most("robot.cycle_ms", r.cycle_ms, MAX_PERIOD_MS);
        if !(1..=BUFFER_CAPACITY).contains(&r.start_depth) {
            c.fail(
                "robot.start_depth",
                format!("must be 1 to {BUFFER_CAPACITY}, got {}", r.start_depth),
            );
        }
        if let Some(t) = r.status_timeout_ms {
            c.positive("robot.status_timeout_ms", t);
            c.at_most("robot.status_timeout_ms", t, MAX_PERIOD_MS);
        }
        let s = &self.sensor;
        if s.interface.is_empty() {
            c.fail("sensor.interface", "must name an interface");
        }
        if s.base_id > 0x7F {
            c.fail(
                "sensor.base_id",
                format!(
                    "must be 0 to 0x7f (11-bit identifiers), got {:#x}",
                    s.base_id
                ),
            );
        }
        if s.timeout_us == 0 {
            c.fail("sensor.timeout_us", "must be positive");
        }
        if s.bias_samples == 0 {
            c.fail("sensor.bias_samples", "must be positive");
        }
        if let Some(p) = s.poll_period_us
            && !(100..=100_000).contains(&p)
        {
            c.fail(
                "sensor.poll_period_us",
                format!("must be 100 to 100000 µs, got {p}"),
            );
        }
        c.all_finite("tool.sensor_in_flange", &self.tool.sensor_in_flange);
        c.all_finite("tool.tip_in_sensor", &self.tool.tip_in_sensor);
        if self.model.path.as_os_str().is_empty() {
            c.fail("model.path", "must name the model file");
        }
        c.non_negative("task.approach_mm", self.task.approach_mm);
        c.positive("task.depth_mm", self.task.depth_mm);
        let t = &self.task;
        if let Some(p) = &t.start_pose_mm_deg {
            c.all_finite("task.start_pose_mm_deg", p);
        }
        for (key, x) in [
            ("task.start_tolerance_mm", t.start_tolerance_mm),
            ("task.start_tolerance_deg", t.start_tolerance_deg),
        ] {
            match x {
                Some(x) if t.start_pose_mm_deg.is_none() => {
                    c.fail(key, format!("{x} given without task.start_pose_mm_deg"))
                }
                Some(x) => {
                    c.positive(key, x);
                }
                None => {}
            }
        }
        c.positive("feed.speed_mm_s", self.feed.speed_mm_s);
        c.positive("feed.stop_force_n", self.feed.stop_force_n);
        let l = &self.limits;
        c.all_positive([
            ("limits.linear_speed_mm_s", l.linear_speed_mm_s),
            ("limits.angular_speed_deg_s", l.angular_speed_deg_s),
            ("limits.linear_accel_mm_s2", l.linear_accel_mm_s2),
            ("limits.angular_accel_deg_s2", l.angular_accel_deg_s2),
            ("limits.linear_jerk_mm_s3", l.linear_jerk_mm_s3),
            ("limits.angular_jerk_deg_s3", l.angular_jerk_deg_s3),
        ]);
        let v = &self.supervisor;
        c.positive("supervisor.max_force_n", v.max_force_n);
        c.positive("supervisor.max_torque_nm", v.max_torque_nm);
        c.positive("supervisor.max_sample_age_ms", v.max_sample_age_ms);
        c.all_finite("supervisor.workspace_min_mm", &v.workspace_min_mm);
        c.all_finite("supervisor.workspace_max_mm", &v.workspace_max_mm);
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            let (lo, hi) = (v.workspace_min_mm[i], v.workspace_max_mm[i]);
            if lo >= hi {
                c.fail(
                    "supervisor.workspace_max_mm",
                    format!("{axis} ({hi}) must be above workspace_min_mm's ({lo})"),
                );
            }
        }
        let t = &self.trial;
        c.positive("trial.jam_time_s", t.jam_time_s);
        c.positive("trial.jam_progress_mm", t.jam_progress_mm);
        c.positive("trial.timeout_s", t.timeout_s);
        c.non_negative("trial.contact_force_n", t.contact_force_n);
        if self.log.dir.as_os_str().is_empty() {
            c.fail("log.dir", "must name a directory");
        }
        if let Some(sc) = &self.schedule {
            c.all_finite("schedule.contact_zone_mm", &sc.contact_zone_mm);
            if sc.contact_zone_mm[0] >= sc.contact_zone_mm[1] {
                c.fail(
                    "schedule.contact_zone_mm",
                    format!("[from, to] must rise, got {:?}", sc.contact_zone_mm),
                );
            }
            c.positive("schedule.contact_speed_mm_s", sc.contact_speed_mm_s);
            c.positive("schedule.deep_speed_mm_s", sc.deep_speed_mm_s);
        }
        if let Some(se) = &self.search {
            c.all_positive([
                ("search.max_depth_mm", se.max_depth_mm),
                ("search.stall_force_n", se.stall_force_n),
                ("search.flat_force_n", se.flat_force_n),
                ("search.stall_time_s", se.stall_time_s),
                ("search.search_force_n", se.search_force_n),
                ("search.force_gain_mm_s_per_n", se.force_gain_mm_s_per_n),
                ("search.pitch_mm", se.pitch_mm),
                ("search.speed_mm_s", se.speed_mm_s),
                ("search.max_radius_mm", se.max_radius_mm),
                ("search.drop_mm", se.drop_mm),
            ]);
        }
        if let Some(rt) = &self.realtime
            && !(0..=98).contains(&rt.priority)
        {
            c.fail(
                "realtime.priority",
                format!("must be 0 (off) or 1–98, got {}", rt.priority),
            );
        }
        if let Some(id) = &self.identify {
            c.all_finite("identify.press_offset_mm", &id.press_offset_mm);
            c.all_positive([
                ("identify.press_from_mm", id.press_from_mm),
                ("identify.press_speed_mm_s", id.press_speed_mm_s),
                ("identify.max_overtravel_mm", id.max_overtravel_mm),
                ("identify.force_limit_n", id.force_limit_n),
                ("identify.step_force_n", id.step_force_n),
                ("identify.dwell_s", id.dwell_s),
            ]);
            if id.press_from_mm > self.task.approach_mm {
                c.fail(
                    "identify.press_from_mm",
                    format!(
                        "must not be above task.approach_mm ({} mm): the press starts below the start pose, got {}",
                        self.task.approach_mm, id.press_from_mm
                    ),
                );
            }
            if id.force_limit_n >= self.supervisor.max_force_n {
                c.fail(
                    "identify.force_limit_n",
                    format!(
                        "must be below supervisor.max_force_n ({} N), got {}",
                        self.supervisor.max_force_n, id.force_limit_n
                    ),
                );
            }
            if id.step_force_n >= id.force_limit_n {
                c.fail(
                    "identify.step_force_n",
                    format!(
                        "must be below identify.force_limit_n ({} N): the step unloads part of the press, got {}",
                        id.force_limit_n, id.step_force_n
                    ),
                );
            }
        }
        if let Some(st) = &self.stability {
            c.positive("stability.kd_linear", st.kd_linear);
            c.positive("stability.kd_angular", st.kd_angular);
            c.positive("stability.ki", st.ki);
            c.non_negative("stability.preload_tolerance", st.preload_tolerance);
        }
        c
    }

    /// The robot cycle.
    pub fn cycle(&self) -> Duration {
        Duration::from_secs_f64(self.robot.cycle_ms * 1e-3)
    }

    /// The Stream Motion client's configuration.
    pub fn client_config(&self) -> ClientConfig {
        let cycle = self.cycle();
        ClientConfig {
            robot: self.robot.address,
            local: self.robot.local,
            cycle,
            start_depth: self.robot.start_depth,
            status_timeout: self
                .robot
                .status_timeout_ms
                .map_or(cycle * 3, |ms| Duration::from_secs_f64(ms * 1e-3)),
            ..ClientConfig::default()
        }
    }

    /// The feed law, SI.
    pub fn feed(&self) -> FeedLaw {
        FeedLaw {
            feed_speed: (self.feed.speed_mm_s * 1e-3) as f32,
            stop_force: self.feed.stop_force_n as f32,
        }
    }

    /// The feed law the stability checks take: `[feed]`'s, at the fastest speed the
    /// schedule commands when there is one (the feed row must hold at every speed).
    pub fn checked_feed(&self) -> FeedLaw {
        let feed = self.feed();
        match self.feed_schedule() {
            Some(s) => FeedLaw {
                feed_speed: s.max_speed(feed.feed_speed),
                ..feed
            },
            None => feed,
        }
    }

    /// `[schedule]`, SI.
    pub fn feed_schedule(&self) -> Option<FeedSchedule> {
        self.schedule.as_ref().map(|s| FeedSchedule {
            contact_zone: (s.contact_zone_mm[0] * 1e-3, s.contact_zone_mm[1] * 1e-3),
            contact_speed: (s.contact_speed_mm_s * 1e-3) as f32,
            deep_speed: (s.deep_speed_mm_s * 1e-3) as f32,
        })
    }

    /// The sensor poller's period (`sensor.poll_period_us`, else 1 ms).
    pub fn poll_period(&self) -> Duration {
        self.sensor
            .poll_period_us
            .map_or(super::poller::PERIOD, Duration::from_micros)
    }

    /// `[realtime]`, or its defaults.
    pub fn realtime(&self) -> RealtimeSettings {
        self.realtime
            .as_ref()
            .map_or_else(RealtimeSettings::default, |r| RealtimeSettings {
                priority: r.priority,
                lock_memory: r.lock_memory,
                control_cpu: r.control_cpu,
                poller_cpu: r.poller_cpu,
            })
    }

    /// `[search]`, SI.
    pub fn search_settings(&self) -> Option<SearchSettings> {
        self.search.as_ref().map(|s| SearchSettings {
            max_depth: s.max_depth_mm * 1e-3,
            stall_force: s.stall_force_n as f32,
            flat_force: s.flat_force_n as f32,
            stall_time: s.stall_time_s,
            search_force: s.search_force_n as f32,
            force_gain: (s.force_gain_mm_s_per_n * 1e-3) as f32,
            pitch: s.pitch_mm * 1e-3,
            speed: s.speed_mm_s * 1e-3,
            max_radius: s.max_radius_mm * 1e-3,
            drop: s.drop_mm * 1e-3,
        })
    }

    /// Where a trial must start, if the file says (`task.start_pose_mm_deg`).
    pub fn start_pose(&self) -> Option<StartPose> {
        let t = &self.task;
        t.start_pose_mm_deg.map(|p| StartPose {
            pose: pose_from_mm_deg(&p),
            tolerance: t.start_tolerance_mm.unwrap_or(DEFAULT_START_TOLERANCE.0) * 1e-3,
            angle_tolerance: t
                .start_tolerance_deg
                .unwrap_or(DEFAULT_START_TOLERANCE.1)
                .to_radians(),
        })
    }

    /// The loop the delay-aware check models: `[delay]`, else the J519 preset at the
    /// robot's cycle.
    pub fn delay(
        &self,
    ) -> Result<crate::check::loop_settings::LoopSettings, crate::check::delay_check::DelayError>
    {
        match self.delay {
            Some(d) => Ok(d),
            None => crate::check::loop_settings::LoopSettings::j519(self.robot.cycle_ms),
        }
    }

    /// The loop model Theorem 1 is checked against: `[stability]`, else the defaults.
    pub fn stability(&self) -> StabilitySettings {
        self.stability
            .as_ref()
            .map_or_else(StabilitySettings::default, |s| StabilitySettings {
                kd_linear: s.kd_linear,
                kd_angular: s.kd_angular,
                ki: s.ki,
                preload_tolerance: s.preload_tolerance,
            })
    }

    /// The controller's settings, SI.
    pub fn insertion_settings(&self) -> InsertionSettings {
        let tip = pose_from_mm_deg(&self.tool.tip_in_sensor);
        let l = &self.limits;
        let v = &self.supervisor;
        let mm = |p: [f64; 3]| p.map(|x| x * 1e-3);
        InsertionSettings {
            sensor_to_tip: Transform::new(
                tip.rotation.to_rotation_matrix().cast::<f32>(),
                Vector3::from(tip.translation.vector).cast::<f32>(),
            ),
            sensor_in_flange: pose_from_mm_deg(&self.tool.sensor_in_flange),
            feed: self.feed(),
            limits: TwistLimits {
                linear_speed: (l.linear_speed_mm_s * 1e-3) as f32,
                angular_speed: l.angular_speed_deg_s.to_radians() as f32,
                linear_accel: (l.linear_accel_mm_s2 * 1e-3) as f32,
                angular_accel: l.angular_accel_deg_s2.to_radians() as f32,
            },
            jerk: (
                l.linear_jerk_mm_s3 * 1e-3,
                l.angular_jerk_deg_s3.to_radians(),
            ),
            cycle: self.robot.cycle_ms * 1e-3,
            approach: self.task.approach_mm * 1e-3,
            depth: self.task.depth_mm * 1e-3,
            jam_time: self.trial.jam_time_s,
            jam_progress: self.trial.jam_progress_mm * 1e-3,
            timeout: self.trial.timeout_s,
            contact_force: self.trial.contact_force_n as f32,
            supervisor: SupervisorLimits {
                max_force: v.max_force_n as f32,
                max_torque: v.max_torque_nm as f32,
                max_sample_age_us: (v.max_sample_age_ms * 1e3).round() as u64,
                workspace_min: mm(v.workspace_min_mm),
                workspace_max: mm(v.workspace_max_mm),
            },
            schedule: self.feed_schedule(),
            search: self.search_settings(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../examples/cell.toml");

    fn parse(text: &str) -> Result<RunConfig, ConfigFileError> {
        RunConfig::parse(text, Path::new("/cell"), "cell.toml")
    }

    fn error(text: &str) -> String {
        match parse(text) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_example_parses_and_converts_to_the_papers_task() {
        let c = parse(EXAMPLE).expect("the example is valid");
        assert_eq!(c.model.path, Path::new("/cell/model.json"));
        assert_eq!(c.log.dir, Path::new("/cell/trials"));
        assert!(!c.model.allow_unstable);
        assert_eq!(c.sensor.base_id, 0x20);
        let s = c.insertion_settings();
        let start = pose_from_mm_deg(&[550.0, 0.0, 400.0, 180.0, 0.0, 0.0]);
        let paper = InsertionSettings::paper(s.sensor_in_flange, 0.06, 2e-3, &start);
        assert_eq!(s.feed, paper.feed);
        assert!((s.limits.angular_speed - paper.limits.angular_speed).abs() < 1e-6);
        assert!((s.limits.linear_accel - paper.limits.linear_accel).abs() < 1e-6);
        assert!((s.jerk.0 - paper.jerk.0).abs() < 1e-9 && (s.jerk.1 - paper.jerk.1).abs() < 1e-2);
        assert_eq!(s.supervisor.max_sample_age_us, 5_000);
        assert_eq!((s.cycle, s.depth, s.approach), (0.008, 0.02, 0.002));
        // The tip 60 mm down the sensor's z, as the paper's set-up.
        let tip = s.tip_in_flange() * nalgebra::Point3::origin();
        let sensor = s.sensor_in_flange * nalgebra::Point3::origin();
        assert!(((tip - sensor).norm() - 0.06).abs() < 1e-6);
        let cc = c.client_config();
        assert_eq!(cc.status_timeout, Duration::from_millis(24));
    }

    #[test]
    fn poses_follow_the_wire_convention() {
        let p = [12.5, -40.0, 300.0, 170.0, -20.0, 35.0];
        let mine = pose_from_mm_deg(&p);
        let wire = crate::stream_motion::wire::pose_from_wire(&[
            12.5, -40.0, 300.0, 170.0, -20.0, 35.0, 0.0, 0.0, 0.0,
        ]);
        assert!((mine.translation.vector - wire.translation.vector).norm() < 1e-9);
        assert!(mine.rotation.angle_to(&wire.rotation) < 1e-6);
    }

    #[test]
    fn a_missing_key_an_unknown_key_and_a_wrong_type_are_named() {
        let missing = EXAMPLE.replace("depth_mm = 20.0", "");
        assert!(error(&missing).contains("depth_mm"), "{}", error(&missing));
        let unknown = EXAMPLE.replace("depth_mm = 20.0", "depth_mm = 20.0\ndepht_mm = 3");
        let e = error(&unknown);
        assert!(e.contains("unknown field") && e.contains("depht_mm"), "{e}");
        let typed = EXAMPLE.replace("cycle_ms = 8.0", "cycle_ms = \"eight\"");
        assert!(error(&typed).contains("cycle_ms"), "{}", error(&typed));
        let table = EXAMPLE.replace("[feed]", "[feeed]");
        assert!(error(&table).contains("feeed"), "{}", error(&table));
        let address = EXAMPLE.replace("192.168.0.10:60015", "192.168.0.10");
        assert!(error(&address).contains("address"), "{}", error(&address));
        let forgot = EXAMPLE.replace("allow_unstable = false", "");
        assert!(
            error(&forgot).contains("allow_unstable"),
            "{}",
            error(&forgot)
        );
    }

    #[test]
    fn bad_values_are_each_named() {
        let bad = EXAMPLE
            .replace("cycle_ms = 8.0", "cycle_ms = -8.0")
            .replace("start_depth = 3", "start_depth = 0")
            .replace("base_id = 0x20", "base_id = 0x80")
            .replace("depth_mm = 20.0", "depth_mm = nan")
            .replace("max_force_n = 40.0", "max_force_n = 0.0")
            .replace("workspace_max_mm = [650.0,", "workspace_max_mm = [400.0,");
        let e = error(&bad);
        for key in [
            "robot.cycle_ms",
            "robot.start_depth",
            "sensor.base_id",
            "task.depth_mm",
            "supervisor.max_force_n",
            "supervisor.workspace_max_mm: x",
        ] {
            assert!(e.contains(key), "{key} not in {e}");
        }
        let pose = EXAMPLE.replace("tip_in_sensor = [0.0, 0.0, -60.0,", "tip_in_sensor = [0.0,");
        assert!(error(&pose).contains("tip_in_sensor"), "{}", error(&pose));
    }

    #[test]
    fn the_feed_schedule_and_the_search_are_off_unless_their_tables_are_given() {
        let c = parse(EXAMPLE).expect("valid");
        let s = c.insertion_settings();
        assert_eq!((s.schedule, s.search), (None, None));
        assert_eq!(c.checked_feed(), c.feed());
        // The example's commented tables, uncommented, are the controller's presets.
        let on = EXAMPLE
            .lines()
            .skip_while(|l| !l.starts_with("# [schedule]"))
            .take_while(|l| !l.starts_with("# [identify]"))
            .map(|l| l.strip_prefix("# ").unwrap_or(l))
            .collect::<Vec<_>>()
            .join("\n");
        let c = parse(&format!("{EXAMPLE}\n{on}")).expect("valid");
        let s = c.insertion_settings();
        let sched = s.schedule.expect("a schedule");
        assert!((sched.contact_zone.0 - FeedSchedule::FAST.contact_zone.0).abs() < 1e-12);
        assert!((sched.contact_zone.1 - FeedSchedule::FAST.contact_zone.1).abs() < 1e-12);
        assert!((sched.contact_speed - FeedSchedule::FAST.contact_speed).abs() < 1e-9);
        assert!((sched.deep_speed - FeedSchedule::FAST.deep_speed).abs() < 1e-9);
        let search = s.search.expect("a search");
        let preset = SearchSettings::CHAMFER_1MM;
        for (got, want) in [
            (search.max_depth, preset.max_depth),
            (f64::from(search.stall_force), f64::from(preset.stall_force)),
            (f64::from(search.flat_force), f64::from(preset.flat_force)),
            (search.stall_time, preset.stall_time),
            (
                f64::from(search.search_force),
                f64::from(preset.search_force),
            ),
            (f64::from(search.force_gain), f64::from(preset.force_gain)),
            (search.pitch, preset.pitch),
            (search.speed, preset.speed),
            (search.max_radius, preset.max_radius),
            (search.drop, preset.drop),
        ] {
            assert!(
                (got - want).abs() < 1e-9 * want.abs().max(1.0),
                "{got} vs {want}"
            );
        }
        // The checks take the schedule's fastest speed, 20 mm/s.
        assert!((c.checked_feed().feed_speed - 0.020).abs() < 1e-9);
        // Strict as the rest: a missing key, an unknown one, a bad value.
        let missing = on.replace("drop_mm = 0.4", "");
        assert!(error(&format!("{EXAMPLE}\n{missing}")).contains("drop_mm"));
        let typo = on.replace("pitch_mm", "pich_mm");
        assert!(error(&format!("{EXAMPLE}\n{typo}")).contains("pich_mm"));
        let bad = on
            .replace("[-0.5, 2.0]", "[2.0, -0.5]")
            .replace("speed_mm_s = 6.0", "speed_mm_s = 0.0");
        let e = error(&format!("{EXAMPLE}\n{bad}"));
        assert!(
            e.contains("schedule.contact_zone_mm") && e.contains("search.speed_mm_s"),
            "{e}"
        );
    }

    #[test]
    fn realtime_defaults_to_fifo_80_with_memory_locked_and_is_checked() {
        assert_eq!(
            parse(EXAMPLE).expect("valid").realtime(),
            RealtimeSettings::default()
        );
        let set =
            format!("{EXAMPLE}\n[realtime]\npriority = 50\nlock_memory = false\npoller_cpu = 1\n");
        let r = parse(&set).expect("valid").realtime();
        assert_eq!(
            (r.priority, r.lock_memory, r.control_cpu, r.poller_cpu),
            (50, false, None, Some(1))
        );
        let bad = set.replace("priority = 50", "priority = 99");
        assert!(error(&bad).contains("realtime.priority: must be 0 (off) or 1–98, got 99"));
        let missing = set.replace("lock_memory = false\n", "");
        assert!(error(&missing).contains("lock_memory"));
    }

    #[test]
    fn a_start_pose_is_optional_and_its_tolerances_need_it() {
        assert_eq!(parse(EXAMPLE).expect("valid").start_pose(), None);
        let with = EXAMPLE.replace(
            "depth_mm = 20.0",
            "depth_mm = 20.0\nstart_pose_mm_deg = [550.0, 0.0, 400.0, 180.0, 0.0, 0.0]",
        );
        let start = parse(&with).expect("valid").start_pose().expect("a start");
        assert!((start.pose.translation.vector.x - 0.55).abs() < 1e-12);
        assert_eq!(start.tolerance, DEFAULT_START_TOLERANCE.0 * 1e-3);
        let tight = with.replace(
            "depth_mm = 20.0",
            "depth_mm = 20.0\nstart_tolerance_mm = 0.5",
        );
        assert_eq!(
            parse(&tight)
                .expect("valid")
                .start_pose()
                .expect("a start")
                .tolerance,
            0.5e-3
        );
        let orphan = EXAMPLE.replace(
            "depth_mm = 20.0",
            "depth_mm = 20.0\nstart_tolerance_deg = 1.0",
        );
        assert!(error(&orphan).contains("task.start_tolerance_deg: 1 given without"));
        let bad = with.replace("400.0, 180.0", "nan, 180.0").replace(
            "depth_mm = 20.0",
            "depth_mm = 20.0\nstart_tolerance_mm = -1.0",
        );
        let e = error(&bad);
        assert!(
            e.contains("task.start_pose_mm_deg") && e.contains("task.start_tolerance_mm"),
            "{e}"
        );
    }

    #[test]
    fn a_delay_section_with_an_arm_gives_the_paper_loop_and_one_with_both_is_refused() {
        let arm = "[delay]\ncycle_ms = 1.0\ntransport_delay_ms = 2.0\n\
                   linear_shaping_lag_ms = 63.2\ntilt_shaping_lag_ms = 93.4\n\
                   lateral_stiffness_n_per_m = [3.3e5, 2.7e6]\n\
                   tilt_stiffness_nm_per_rad = [300.0, 2.5e4]\n\
                   axial_stiffness_n_per_m = [5.0e5, 4.7e6]\ngain_margin = 2.0\n\
                   [delay.arm]\nmass_kg = 10.0\ninertia_kg_m2 = 0.05\n\
                   kp_linear_n_s_per_m = 1000.0\nkp_angular_nm_s_per_rad = 1.0\n\
                   ki_linear_n_per_m = 1.0\nki_angular_nm_per_rad = 1.0\n";
        let c = parse(&format!("{EXAMPLE}\n{arm}")).expect("valid");
        let delay = c.delay().expect("a loop");
        let paper = crate::check::loop_settings::LoopSettings::paper().expect("preset");
        assert_eq!(delay.arm, paper.arm);
        let (loops, _) = delay.loops().expect("valid loops");
        assert_eq!(
            loops.axial.profile.arm,
            Some(paper.arm.expect("arm").linear())
        );
        assert_eq!(loops.tilt.profile.arm.map(|a| a.mass), Some(0.05));
        // An arm and a servo bandwidth model the same stage: refused by the loop.
        let both = arm.replace(
            "gain_margin = 2.0",
            "gain_margin = 2.0\nservo_bandwidth_hz = 25.0",
        );
        let c = parse(&format!("{EXAMPLE}\n{both}")).expect("parses");
        let refused = c.delay().and_then(|d| d.loops().map(|_| ()));
        assert_eq!(
            refused,
            Err(crate::check::delay_check::DelayError::ArmAndServo)
        );
        let typo = arm.replace("mass_kg", "mass_kgg");
        assert!(error(&format!("{EXAMPLE}\n{typo}")).contains("mass_kgg"));
    }

    /// Found by fuzzing (tools/fuzz, `cell_config`): these parsed, then `cycle()` and
    /// `client_config()` panicked converting them to a `Duration`.
    #[test]
    fn a_cycle_or_status_timeout_too_long_for_a_duration_is_refused() {
        let cycle = EXAMPLE.replace("cycle_ms = 8.0", "cycle_ms = 1e300");
        assert!(error(&cycle).contains("robot.cycle_ms: must be at most"));
        let timeout = EXAMPLE.replace("cycle_ms = 8.0", "cycle_ms = 8.0\nstatus_timeout_ms = 1e20");
        assert!(error(&timeout).contains("robot.status_timeout_ms: must be at most"));
    }

    #[test]
    fn optional_keys_take_their_defaults_and_the_status_timeout_can_be_set() {
        let c =
            parse(&EXAMPLE.replace("cycle_ms = 8.0", "cycle_ms = 8.0\nstatus_timeout_ms = 2000"))
                .expect("valid");
        assert_eq!(c.client_config().status_timeout, Duration::from_secs(2));
        assert_eq!(c.robot.local, any_local());
        assert_eq!(c.stability(), StabilitySettings::default());
        assert!(c.sensor.bias_file.is_none());
        let with_bias = parse(&EXAMPLE.replace("# bias_file", "bias_file")).expect("valid");
        assert_eq!(
            with_bias.sensor.bias_file.as_deref(),
            Some(Path::new("/cell/bias.json"))
        );
    }

    #[test]
    fn the_identify_table_parses_and_its_limits_are_checked_against_the_task() {
        assert_eq!(parse(EXAMPLE).expect("valid").identify, None);
        let table = EXAMPLE
            .lines()
            .skip_while(|l| !l.starts_with("# [identify]"))
            .take_while(|l| !l.starts_with("# [delay]"))
            .map(|l| l.strip_prefix("# ").unwrap_or(l))
            .collect::<Vec<_>>()
            .join("\n");
        let with = format!("{EXAMPLE}\n{table}");
        let id = parse(&with).expect("valid").identify.expect("[identify]");
        assert_eq!(id.press_offset_mm, [30.0, 0.0]);
        assert!(id.press_speed_mm_s == 0.05 && id.force_limit_n == 10.0);
        for (from, to, key) in [
            (
                "press_from_mm = 0.5",
                "press_from_mm = 3.0",
                "identify.press_from_mm",
            ),
            (
                "force_limit_n = 10.0",
                "force_limit_n = 45.0",
                "identify.force_limit_n",
            ),
            (
                "step_force_n = 3.0",
                "step_force_n = 12.0",
                "identify.step_force_n",
            ),
            ("dwell_s = 0.4", "dwell_s = -1.0", "identify.dwell_s"),
            (
                "press_offset_mm = [30.0, 0.0]",
                "press_offset_mm = [nan, 0.0]",
                "identify.press_offset_mm",
            ),
        ] {
            let bad = with.replace(from, to);
            assert!(error(&bad).contains(key), "{key}: {}", error(&bad));
        }
    }
}
