//! `cellsim`: the virtual cell. Starts the virtual FANUC on 127.0.0.1:60015 with the
//! peg-hole physics following its flange, and (with `--can vcan0`) the virtual Mini45
//! reading the physics on a SocketCAN interface; serves until killed.

use std::net::SocketAddr;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use tools::cell::{Layout, PhysicsHook};
use tools::mini45::{Mini45Config, VirtualMini45, serve};
use tools::physics::sim::CellConfig;
use tools::virtual_fanuc::{self, Clock, Config, Phase, Server, VirtualFanuc};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ClockMode {
    /// A status every cycle of wall time.
    RealTime,
    /// The next status as soon as the newest is answered.
    LockStep,
}

#[derive(Debug, Parser)]
#[command(about = "The virtual cell: a virtual FANUC speaking Stream Motion on UDP")]
struct Args {
    /// Address to serve Stream Motion on.
    #[arg(long, default_value_t = virtual_fanuc::default_addr())]
    addr: SocketAddr,
    /// How cycles are timed.
    #[arg(long, value_enum, default_value_t = ClockMode::RealTime)]
    clock: ClockMode,
    /// Interpolation cycle, ms.
    #[arg(long, default_value_t = 8)]
    cycle_ms: u64,
    /// Commands buffered before motion starts ($STMO.$START_MOVE).
    #[arg(long, default_value_t = Config::default().start_depth)]
    start_depth: usize,
    /// Serve the virtual Mini45, loaded by the physics, on this SocketCAN interface.
    #[arg(long)]
    can: Option<String>,
    /// Height of the peg tip above the hole at the robot's home pose, mm.
    #[arg(long, default_value_t = 5.0)]
    approach_mm: f64,
    /// Sensor origin's distance from the flange along the tool axis, mm.
    #[arg(long, default_value_t = 30.0)]
    sensor_offset_mm: f64,
}

fn main() -> std::io::Result<()> {
    let args = Args::parse();
    let cfg = Config {
        cycle: Duration::from_millis(args.cycle_ms.max(1)),
        start_depth: args.start_depth,
        ..Config::default()
    };
    let clock = match args.clock {
        ClockMode::RealTime => Clock::RealTime,
        ClockMode::LockStep => Clock::LOCK_STEP,
    };
    let mut robot = VirtualFanuc::new(cfg);
    let home = robot.flange();
    let physics = CellConfig::default();
    let layout = Layout::below(
        &home,
        args.sensor_offset_mm * 1e-3,
        physics.geometry.peg_length,
        args.approach_mm * 1e-3,
    );
    let mut hook = PhysicsHook::new(physics, layout, &home, cfg.cycle.as_secs_f64());
    if let Some(interface) = args.can.clone() {
        let sensor = VirtualMini45::new(Mini45Config::default(), Box::new(hook.load()))
            .ok_or_else(|| std::io::Error::other("singular calibration"))?;
        std::thread::spawn(move || {
            if let Err(e) = serve(sensor, &interface, Default::default()) {
                eprintln!("cellsim: virtual Mini45 on {interface}: {e}");
            }
        });
    }
    // Follow the flange with the physics; say why the robot stopped, once per stop.
    let mut last = Phase::Idle;
    robot.set_hook(move |cycle| {
        hook.on_cycle(cycle);
        if cycle.phase != last {
            if let Phase::Faulted(alarm) = cycle.phase {
                eprintln!("cellsim: seq {}: robot stopped: {alarm}", cycle.seq);
            }
            last = cycle.phase;
        }
    });
    let server = Server::spawn(args.addr, clock, robot)?;
    eprintln!(
        "cellsim: virtual FANUC (LR Mate 200iD/7L) on {} ({:?}, {} ms cycle, start depth {}), peg-hole physics following the flange",
        server.local_addr(),
        args.clock,
        cfg.cycle.as_millis(),
        cfg.start_depth
    );
    loop {
        std::thread::park();
    }
}
