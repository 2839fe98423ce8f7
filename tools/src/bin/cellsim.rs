//! `cellsim`: the virtual cell. Starts the virtual FANUC on 127.0.0.1:60015 with the
//! peg-hole physics following its flange, and (with `--can vcan0`) the virtual Mini45
//! reading the physics on a SocketCAN interface; serves until killed.

use std::net::SocketAddr;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use tools::cell::physics::sim::CellConfig;
use tools::cell::wiring::{Layout, PhysicsHook};
use tools::devices::virtual_fanuc::{self, Clock, Config, Phase, Server, VirtualFanuc};
use tools::devices::virtual_mini45::{Mini45Config, VirtualMini45, serve};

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
    /// Where the hole's axis is, from the peg tip's at the home pose, along the hole
    /// frame's x and y, mm: a start off the axis, whose peg meets the chamfer.
    #[arg(long, num_args = 2, value_names = ["X", "Y"], default_values_t = [0.0, 0.0])]
    hole_offset_mm: Vec<f64>,
    /// Sensor origin's distance from the flange along the tool axis, mm.
    #[arg(long, default_value_t = 30.0)]
    sensor_offset_mm: f64,
    /// The virtual cell as a TOML file (tools/cells/j519.toml is the shipped one): its
    /// physics, servo, sensor noise and Stream Motion cycle; a `j519` profile only.
    /// Without it: the default physics (`CellConfig::default`), noiseless.
    #[arg(long, value_name = "FILE")]
    cell: Option<std::path::PathBuf>,
    /// Run the virtual cell's receiving under SCHED_FIFO at this priority (1–98; the
    /// virtual Mini45 one above), the physics at normal scheduling below them, as a
    /// separate machine's interfaces would answer; a warning if refused.
    #[arg(long)]
    realtime_priority: Option<i32>,
    /// Keep every thread on this CPU (a separate machine's share of this one).
    #[arg(long)]
    cpu: Option<usize>,
}

fn main() -> std::io::Result<()> {
    let args = Args::parse();
    if let Some(cpu) = args.cpu {
        // Before any thread starts: each inherits it.
        let thread = host::controller::realtime::this_thread();
        if let Err(e) = host::controller::realtime::pin(thread, cpu) {
            eprintln!("cellsim: WARNING: CPU {cpu} refused: {e}");
        }
    }
    if let Some(priority) = args.realtime_priority {
        let thread = host::controller::realtime::this_thread();
        match host::controller::realtime::make_realtime(thread, priority, None) {
            Ok(()) => eprintln!("cellsim: SCHED_FIFO {priority}, CPU {:?}", args.cpu),
            Err(e) => eprintln!("cellsim: WARNING: SCHED_FIFO {priority} refused: {e}"),
        }
    }
    let (physics, cycle) = match &args.cell {
        Some(path) => {
            let cell =
                tools::cell::cell_file::VirtualCell::load(path).map_err(std::io::Error::other)?;
            match cell.robot {
                tools::cell::robot::RobotProfile::J519 { cycle } => (cell.physics, cycle),
                _ => {
                    return Err(std::io::Error::other(format!(
                        "{}: cellsim serves Stream Motion: the cell's [robot] must be j519",
                        path.display()
                    )));
                }
            }
        }
        None => (
            CellConfig::default(),
            Duration::from_millis(args.cycle_ms.max(1)),
        ),
    };
    let cfg = Config {
        cycle,
        start_depth: args.start_depth,
        ..Config::default()
    };
    let clock = match args.clock {
        ClockMode::RealTime => Clock::RealTime,
        ClockMode::LockStep => Clock::LOCK_STEP,
    };
    let mut robot = VirtualFanuc::new(cfg);
    let home = robot.flange();
    let offset = match args.hole_offset_mm.as_slice() {
        &[x, y] => [x * 1e-3, y * 1e-3],
        _ => [0.0, 0.0], // clap takes exactly two
    };
    let layout = Layout::below(
        &home,
        args.sensor_offset_mm * 1e-3,
        physics.geometry.peg_length,
        args.approach_mm * 1e-3,
    )
    .offset(offset);
    let mut hook = PhysicsHook::new(physics, layout, &home, cfg.cycle.as_secs_f64());
    // At rest on its mount before a client takes the sensor's bias.
    hook.settle(0.2);
    if let Some(interface) = args.can.clone() {
        let gauges = Mini45Config {
            noise_counts: physics.gauge_noise_counts,
            ..Mini45Config::default()
        };
        let sensor = VirtualMini45::new(gauges, Box::new(hook.load()))
            .ok_or_else(|| std::io::Error::other("singular calibration"))?;
        let (priority, cpu) = (args.realtime_priority, args.cpu);
        std::thread::spawn(move || {
            // The sensor is its own hardware: it answers ahead of the robot's physics.
            if let Some(p) = priority {
                let thread = host::controller::realtime::this_thread();
                if let Err(e) = host::controller::realtime::make_realtime(thread, p + 1, cpu) {
                    eprintln!(
                        "cellsim: WARNING: virtual Mini45 at SCHED_FIFO {}: {e}",
                        p + 1
                    );
                }
            }
            if let Err(e) = serve(sensor, &interface, Default::default()) {
                eprintln!("cellsim: virtual Mini45 on {interface}: {e}");
            }
        });
    }
    // Follow the flange with the physics; say why the robot stopped, once per stop.
    let mut last = Phase::Idle;
    // The physics must keep up with wall time: how long each cycle's took, said with
    // every stop (a physics slower than the cycle starves the robot's receiving).
    let budget = cfg.cycle;
    let (mut longest, mut over) = (Duration::ZERO, 0u64);
    // With --realtime-priority the physics (the hook runs on the clock thread) goes back
    // to normal scheduling: a controller takes commands in while it interpolates, so the
    // receiving must preempt a physics that takes most of a cycle, and a physics under
    // SCHED_FIFO starved the kernel's softirq thread (loopback delivery) on an emulated CPU.
    let mut physics_to_normal = args.realtime_priority.is_some();
    robot.set_hook(move |cycle| {
        if std::mem::take(&mut physics_to_normal) {
            let thread = host::controller::realtime::this_thread();
            if let Err(e) = host::controller::realtime::make_normal(thread) {
                eprintln!("cellsim: WARNING: physics at normal scheduling: {e}");
            }
        }
        let began = std::time::Instant::now();
        hook.on_cycle(cycle);
        let took = began.elapsed();
        longest = longest.max(took);
        over += u64::from(took > budget);
        if took > 5 * budget {
            eprintln!(
                "cellsim: seq {}: the physics took {:.1} ms for one {} ms cycle",
                cycle.seq,
                took.as_secs_f64() * 1e3,
                budget.as_millis()
            );
        }
        if cycle.phase != last {
            if let Phase::Faulted(alarm) = cycle.phase {
                eprintln!(
                    "cellsim: seq {}: robot stopped: {alarm} (physics: longest cycle {:.1} ms, {over} cycles over {} ms)",
                    cycle.seq,
                    longest.as_secs_f64() * 1e3,
                    budget.as_millis()
                );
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
