//! `cellsim`: the virtual cell. Starts the virtual FANUC on 127.0.0.1:60015 and serves until
//! killed.

use std::net::SocketAddr;
use std::time::Duration;

use clap::{Parser, ValueEnum};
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
    // Say why the robot stopped, once per stop.
    let mut last = Phase::Idle;
    robot.set_hook(move |cycle| {
        if cycle.phase != last {
            if let Phase::Faulted(alarm) = cycle.phase {
                eprintln!("cellsim: seq {}: robot stopped: {alarm}", cycle.seq);
            }
            last = cycle.phase;
        }
    });
    let server = Server::spawn(args.addr, clock, robot)?;
    eprintln!(
        "cellsim: virtual FANUC (LR Mate 200iD/7L) on {} ({:?}, {} ms cycle, start depth {})",
        server.local_addr(),
        args.clock,
        cfg.cycle.as_millis(),
        cfg.start_depth
    );
    loop {
        std::thread::park();
    }
}
