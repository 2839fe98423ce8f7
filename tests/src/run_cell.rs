//! The virtual cell `pegctl run` is tested against (`tests/run.rs`, `tests/run_signal.rs`):
//! the virtual FANUC over loopback UDP in lock-step with the physics following its
//! flange, the virtual Mini45 on an in-process CAN bus read through the shared driver,
//! and a cell file written as an engineer would.

use std::cell::Cell as Counter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use host::controller::config::RunConfig;
use host::controller::run::{self, RunError, RunOptions, RunSummary};
use host::controller::{PollOnDemand, SampleSource, SensorFault, SensorSample};
use host::model::ModelFile;
use nalgebra::{Isometry3, SMatrix};
use shared::ati::Session;
use shared::gmr::JointGaussian;
use tools::cell::physics::sim::{CellConfig, JointParams};
use tools::cell::wiring::{Layout, PhysicsHook};
use tools::devices::virtual_fanuc::{Clock, Config, Server, VirtualFanuc};
use tools::devices::virtual_mini45::{LoopbackBus, Mini45Config, SimClock, VirtualMini45};

/// The sensor 30 mm out from the flange, as in the example file.
pub const SENSOR_MM: f64 = 30.0;
/// The tip's height above the hole at the start, mm.
pub const APPROACH_MM: f64 = 2.0;

/// A constant lateral and tilt admittance of `gain` (mm/s per N; °/s per N·m ÷ 4):
/// positive yields to the contact, negative pushes into it (fails Theorem 1's (15)).
pub fn damper(gain: f64) -> JointGaussian {
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a[(0, 0)] = gain * 1e-3;
    a[(1, 1)] = gain * 1e-3;
    a[(2, 3)] = (gain / 4.0).to_radians();
    a[(3, 4)] = (gain / 4.0).to_radians();
    JointGaussian::constant_admittance(&a)
}

/// The virtual cell: the hole below the robot's home pose, 0.3 mm to the side.
pub struct VirtualCell {
    pub server: Server,
    pub home: Isometry3<f64>,
    pub peg_length_mm: f64,
    pub sensor: PollOnDemand<LoopbackBus, SimClock>,
}

/// The virtual cell on the soft mount.
pub fn virtual_cell() -> VirtualCell {
    virtual_cell_with(CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    })
}

/// Where the hole is for a robot whose flange is at `home`: its top face
/// [`APPROACH_MM`] below the tip of a peg `peg_length` m long, 0.3 mm off the peg's
/// axis (the chamfer catches the tip, the law centres it).
pub fn layout(home: &Isometry3<f64>, peg_length: f64) -> Layout {
    Layout::below(home, SENSOR_MM * 1e-3, peg_length, APPROACH_MM * 1e-3).offset([0.3e-3, 0.0])
}

/// What a trial log says the admittance law did in contact, from the log alone (its
/// wrenches and commanded tip poses processed as a demonstration's: tip frame).
#[derive(Clone, Copy, Debug)]
pub struct LawInContact {
    /// Contact samples (the contact phase the processing trims to).
    pub samples: usize,
    /// The largest lateral force met, N.
    pub peak_lateral_force: f64,
    /// The largest commanded lateral speed, m/s.
    pub peak_lateral_speed: f64,
    /// Σ v·F over the lateral axes, over Σ |v| |F|: +1 when the command always moved
    /// along the contact's push (yielded), −1 when always against it.
    pub yielding: f64,
}

/// [`LawInContact`] of the trial log at `path`; an error if it does not read clean or
/// holds no contact.
pub fn law_in_contact(path: &Path) -> Result<LawInContact, String> {
    let log = host::record::read_log(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if !log.report.is_clean() {
        return Err(format!("{}: {}", path.display(), log.report.summary()));
    }
    let samples = host::chain::contact_samples(&log)
        .map_err(|e| format!("{}: no contact phase: {e}", path.display()))?;
    let (mut along, mut total) = (0.0, 0.0);
    let (mut force, mut speed) = (0.0f64, 0.0f64);
    for s in &samples {
        let (f, v) = ([s[0], s[1]], [s[6], s[7]]);
        along += f[0] * v[0] + f[1] * v[1];
        total += f[0].hypot(f[1]) * v[0].hypot(v[1]);
        force = force.max(f[0].hypot(f[1]));
        speed = speed.max(v[0].hypot(v[1]));
    }
    Ok(LawInContact {
        samples: samples.len(),
        peak_lateral_force: force,
        peak_lateral_speed: speed,
        yielding: along / total.max(f64::MIN_POSITIVE),
    })
}

/// The virtual cell with `physics` (its drive a position servo, as Stream Motion's).
pub fn virtual_cell_with(physics: CellConfig) -> VirtualCell {
    let peg_length = physics.geometry.peg_length;
    let mut robot = VirtualFanuc::new(Config::default());
    let home = robot.flange();
    let layout = layout(&home, peg_length);
    let cycle = robot.config().cycle.as_secs_f64();
    let mut hook = PhysicsHook::new(physics, layout, &home, cycle);
    hook.settle(0.2);
    let load = hook.load();
    robot.set_hook(move |c| hook.on_cycle(c));
    let server = Server::spawn(
        SocketAddr::from(([127, 0, 0, 1], 0)),
        Clock::LOCK_STEP,
        robot,
    )
    .expect("the virtual FANUC binds loopback");
    let clock = SimClock::default();
    let gauges = Mini45Config {
        noise_counts: physics.gauge_noise_counts,
        ..Mini45Config::default()
    };
    let mini45 = VirtualMini45::new(gauges, Box::new(load)).expect("calibration");
    let base_id = mini45.config().base_id;
    let mut session = Session::open(
        LoopbackBus::new(mini45, clock.clone()),
        clock,
        base_id,
        2_000,
    )
    .expect("the virtual Mini45 answers");
    session.take_bias(32).expect("bias at rest");
    VirtualCell {
        server,
        home,
        peg_length_mm: peg_length * 1e3,
        sensor: PollOnDemand::new(session),
    }
}

/// A cell configuration for `cell`, written as an engineer would (relative paths).
pub fn config_text(cell: &VirtualCell) -> String {
    config_text_for(cell.server.local_addr(), &cell.home, cell.peg_length_mm)
}

/// `pegctl identify`'s `[identify]` table for these cells: the press on the top face
/// 30 mm beside the hole, slow, and a 3 N step.
pub const IDENTIFY: &str = "
[identify]
press_offset_mm = [30.0, 0.0]   # on the top face, beside the hole and its chamfer
press_from_mm = 0.5
press_speed_mm_s = 0.05
max_overtravel_mm = 1.0
force_limit_n = 10.0
step_force_n = 3.0
dwell_s = 0.4
";

/// The same for a robot at `address` whose flange starts at `home`, with a peg
/// `peg_length_mm` long (a virtual cell in another process: `cellsim`).
pub fn config_text_for(address: SocketAddr, home: &Isometry3<f64>, peg_length_mm: f64) -> String {
    let p = home.translation.vector * 1e3;
    let (lo, hi) = (p.map(|x| x - 100.0), p.map(|x| x + 100.0));
    format!(
        r#"
[robot]
address = "{address}"
local = "127.0.0.1:0"
cycle_ms = 8.0
start_depth = 3
status_timeout_ms = 2000.0   # lock-step: a status comes once the physics has run

[sensor]
interface = "vcan-unused"
base_id = 0x20
timeout_us = 2000

[tool]
sensor_in_flange = [0.0, 0.0, {SENSOR_MM}, 180.0, 0.0, 0.0]
tip_in_sensor = [0.0, 0.0, -{length}, 0.0, 0.0, 0.0]

[model]
path = "model.json"
allow_unstable = false

[task]
approach_mm = {APPROACH_MM}
depth_mm = 20.0

[feed]
speed_mm_s = 8.0                 # the paper's 10 mm/s sits on the feed row's cap here (margin 2.00)
stop_force_n = 20.0

[limits]
linear_speed_mm_s = 20.0
angular_speed_deg_s = 10.0
linear_accel_mm_s2 = 500.0
angular_accel_deg_s2 = 286.5
linear_jerk_mm_s3 = 5000.0
angular_jerk_deg_s3 = 1146.0

[supervisor]
max_force_n = 40.0
max_torque_nm = 3.0
max_sample_age_ms = 5.0
workspace_min_mm = [{}, {}, {}]
workspace_max_mm = [{}, {}, {}]

[trial]
jam_time_s = 1.0
jam_progress_mm = 0.1
timeout_s = 10.0
contact_force_n = 0.5

[log]
dir = "trials"

# The loop this virtual cell closes: Stream Motion at 8 ms with the virtual FANUC's
# start depth 3 and its servo (16 ms, 25 Hz), the jerk limits above at their largest
# step, against the soft 2 kN/m mount, its 300 N·m/rad tilt spring and 20 kN/m axial.
[delay]
cycle_ms = 8.0
transport_delay_ms = 40.0
linear_shaping_lag_ms = 63.2
tilt_shaping_lag_ms = 93.4
servo_bandwidth_hz = 25.0
lateral_stiffness_n_per_m = [2000.0, 2000.0]
tilt_stiffness_nm_per_rad = [300.0, 300.0]
axial_stiffness_n_per_m = [20000.0, 20000.0]
gain_margin = 2.0
"#,
        lo.x,
        lo.y,
        lo.z,
        hi.x,
        hi.y,
        hi.z,
        length = peg_length_mm,
    )
}

/// A fresh folder with `cell.toml` and `model.json` (the mixture `model`).
pub fn cell_folder(name: &str, cell: &VirtualCell, model: JointGaussian) -> (PathBuf, RunConfig) {
    let dir = std::env::temp_dir().join(format!("pegctl-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    ModelFile::new("test damper", vec![model])
        .save(&dir.join("model.json"))
        .expect("model written");
    let path = dir.join("cell.toml");
    std::fs::write(&path, config_text(cell)).expect("config written");
    let config = RunConfig::load(&path).expect("the config is valid");
    (dir, config)
}

/// A sensor that counts how often it is asked.
pub struct Counted<'a, S> {
    pub inner: &'a mut S,
    pub asked: &'a Counter<u64>,
}

impl<S: SampleSource> SampleSource for Counted<'_, S> {
    fn newest(&mut self) -> Result<SensorSample, SensorFault> {
        self.asked.set(self.asked.get() + 1);
        self.inner.newest()
    }
}

pub fn run_once(
    config: &RunConfig,
    cell: &mut VirtualCell,
    allow_unstable: bool,
    asked: &Counter<u64>,
    trials: u32,
) -> (Result<RunSummary, RunError>, String) {
    let mut sensor = Counted {
        inner: &mut cell.sensor,
        asked,
    };
    run_with(config, &mut sensor, allow_unstable, trials)
}

/// `pegctl run`'s library entry point on `sensor`: its result and what it printed.
pub fn run_with(
    config: &RunConfig,
    sensor: &mut dyn SampleSource,
    allow_unstable: bool,
    trials: u32,
) -> (Result<RunSummary, RunError>, String) {
    let mut out = Vec::new();
    let options = RunOptions {
        trials,
        allow_unstable,
    };
    let result = run::run(config, &options, sensor, &mut out);
    (result, String::from_utf8_lossy(&out).into_owned())
}

/// `cell.toml` with `task.start_pose_mm_deg` at the robot's home moved by `dx_mm` in x.
pub fn with_start_pose(dir: &Path, cell: &VirtualCell, dx_mm: f64) -> RunConfig {
    let home = host::stream_motion::wire::pose_to_wire(&cell.home);
    let start = format!(
        "depth_mm = 20.0\nstart_pose_mm_deg = [{}, {}, {}, {}, {}, {}]",
        f64::from(home[0]) + dx_mm,
        home[1],
        home[2],
        home[3],
        home[4],
        home[5]
    );
    let path = dir.join("cell.toml");
    std::fs::write(&path, config_text(cell).replace("depth_mm = 20.0", &start))
        .expect("config written");
    RunConfig::load(&path).expect("the config is valid")
}
