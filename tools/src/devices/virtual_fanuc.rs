//! A virtual FANUC controller speaking Stream Motion v1, as a library.
//!
//! [`VirtualFanuc`] is the controller as a pure state machine, with no socket and no clock: it
//! takes datagrams ([`VirtualFanuc::receive`]) and runs interpolation cycles
//! ([`VirtualFanuc::tick`]), each yielding the status to send. The controller's rules (command
//! buffer, sequence, limits) are `host::stream_motion::rules`, the very code the PC client
//! mirrors. [`Server`] puts it on a UDP socket with one of two clocks:
//! - [`Clock::RealTime`]: a status every cycle of wall time, as a real controller;
//! - [`Clock::LockStep`]: the next cycle runs as soon as the command answering the newest
//!   status arrives, so a simulation runs as fast as the client answers, and reproducibly.
//!
//! A hook ([`VirtualFanuc::set_hook`]) sees every cycle: the executed command and the
//! commanded joints and flange pose, for a physics engine to follow.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use host::stream_motion::kinematics;
use host::stream_motion::rules::{
    self, Alarm, BUFFER_CAPACITY, CommandBuffer, DEFAULT_START_DEPTH, JointLimits, MotionCheck,
};
use host::stream_motion::wire::{
    self, Command, CommandPosition, FromRobot, LimitKind, LimitTable, PORT, Status, StatusFlags,
    ToRobot, VERSION,
};
use nalgebra::Isometry3;

/// The documented default of `$STMO.$START_MOVE`, the commands a J519 controller queues
/// before it starts to move: UnderAutomation's Stream Motion documentation, "`$STMO.$START_MOVE`
/// Number of positions received before the robot starts to move. Keep it low (default 1)"
/// (docs/cell-parameters.md). The virtual cell's `j519` profile runs with it, on both ends.
///
/// [`Config::default`] keeps [`DEFAULT_START_DEPTH`] (3, no source): the PC client's mirror
/// (`host::stream_motion::ClientConfig::default`) uses the same constant and must agree
/// with the controller, and every pairing of the two defaults (tests, benches, `cellsim`)
/// relies on that.
pub const START_MOVE_DOCUMENTED: usize = 1;

/// The controller's settings.
#[derive(Clone, Copy, Debug)]
pub struct Config {
    /// Interpolation cycle (`$STMO.$COM_INT`).
    pub cycle: Duration,
    /// Commands queued before motion starts (`$STMO.$START_MOVE`).
    pub start_depth: usize,
    /// Commands the buffer holds.
    pub capacity: usize,
    /// The limits the controller reports and enforces.
    pub limits: JointLimits,
    /// Joints at power-up (rad, FANUC convention).
    pub home: [f64; 6],
}

impl Default for Config {
    fn default() -> Self {
        Self {
            cycle: Duration::from_millis(8),
            start_depth: DEFAULT_START_DEPTH,
            capacity: BUFFER_CAPACITY,
            limits: JointLimits::lr_mate_200id_7l(),
            // Flange pointing down, clear of the wrist singularity.
            home: [0.0, 0.0, 0.0, 0.0, -core::f64::consts::FRAC_PI_2, 0.0],
        }
    }
}

/// Where the controller is in a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for a start packet; no statuses.
    Idle,
    /// Sending statuses and taking commands.
    Streaming,
    /// The last-data command was executed; statuses say not ready until a stop.
    Finished,
    /// Stopped by this alarm; statuses say not ready until a stop or a new start.
    Faulted(Alarm),
}

/// What one cycle did, for the hook.
#[derive(Clone, Copy, Debug)]
pub struct Cycle {
    pub seq: u32,
    /// Controller time at this cycle (s).
    pub time: f64,
    /// The command executed this cycle, if any.
    pub executed: Option<Command>,
    /// Commanded joints (rad, FANUC convention).
    pub joints: [f64; 6],
    /// Commanded flange pose in the world frame.
    pub flange: Isometry3<f64>,
    pub phase: Phase,
}

/// Counters of what the controller was sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub statuses: u64,
    pub commands: u64,
    /// Datagrams from another address than the streaming client's, dropped.
    pub foreign: u64,
    /// Datagrams that did not decode, dropped.
    pub malformed: u64,
}

/// What a received datagram asks of the caller.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Received {
    /// A reply for the sender.
    pub reply: Option<FromRobot>,
    /// The newest status was answered (or a session started): a lock-step clock runs the
    /// next cycle now.
    pub step: bool,
}

type Hook = Box<dyn FnMut(&Cycle) + Send>;

pub struct VirtualFanuc {
    cfg: Config,
    /// The tables sent, and the limits read back from them: what the client learns.
    tables: Vec<LimitTable>,
    checked: JointLimits,
    phase: Phase,
    /// The alarm of this session, kept after the stop that follows it.
    last_alarm: Option<Alarm>,
    peer: Option<SocketAddr>,
    seq: u32,
    cycles: u64,
    buffer: CommandBuffer,
    motion: MotionCheck,
    joints: [f64; 6],
    hook: Option<Hook>,
    stats: Stats,
}

impl VirtualFanuc {
    pub fn new(cfg: Config) -> Self {
        let interval_ms = cfg.cycle.as_millis() as u32;
        let tables: Vec<LimitTable> = (1..=9)
            .flat_map(|axis| LimitKind::ALL.map(|k| cfg.limits.table(axis, k, interval_ms)))
            .collect();
        let checked = JointLimits::from_tables(&tables).unwrap_or(cfg.limits);
        let dt = cfg.cycle.as_secs_f64();
        Self {
            tables,
            checked,
            phase: Phase::Idle,
            last_alarm: None,
            peer: None,
            seq: 0,
            cycles: 0,
            buffer: CommandBuffer::new(cfg.start_depth, cfg.capacity),
            motion: MotionCheck::at_rest(checked, dt, cfg.home),
            joints: cfg.home,
            hook: None,
            stats: Stats::default(),
            cfg,
        }
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    /// The alarm that stopped the robot, if one did.
    pub fn alarm(&self) -> Option<Alarm> {
        match self.phase {
            Phase::Faulted(a) => Some(a),
            _ => None,
        }
    }
    /// The alarm that stopped this session, even after a stop packet idled the robot.
    pub fn last_alarm(&self) -> Option<Alarm> {
        self.last_alarm
    }
    /// Commanded joints (rad, FANUC convention).
    pub fn joints(&self) -> [f64; 6] {
        self.joints
    }
    /// Commanded flange pose in the world frame.
    pub fn flange(&self) -> Isometry3<f64> {
        kinematics::forward(&self.joints)
    }
    pub fn stats(&self) -> Stats {
        self.stats
    }
    /// The address the current session streams to.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Streaming out its buffer after the last-data command: the client sends nothing more,
    /// so a lock-step clock runs these cycles without waiting for one.
    pub fn is_finishing(&self) -> bool {
        self.phase == Phase::Streaming && self.buffer.last_queued()
    }

    /// Calls `hook` after every cycle.
    pub fn set_hook(&mut self, hook: impl FnMut(&Cycle) + Send + 'static) {
        self.hook = Some(Box::new(hook));
    }

    /// Handles one datagram from `from`.
    pub fn receive(&mut self, bytes: &[u8], from: SocketAddr) -> Received {
        let packet = match ToRobot::decode(bytes) {
            Ok(p) => p,
            Err(_) => {
                self.stats.malformed += 1;
                return Received::default();
            }
        };
        // A session belongs to the client that started it.
        if self.peer.is_some_and(|peer| peer != from) && self.phase != Phase::Idle {
            self.stats.foreign += 1;
            return Received::default();
        }
        let reply = |p| Received {
            reply: Some(p),
            step: false,
        };
        match packet {
            ToRobot::Start if self.phase == Phase::Streaming => Received::default(),
            ToRobot::Start => {
                self.begin(from);
                Received {
                    reply: None,
                    step: true,
                }
            }
            ToRobot::Stop => {
                self.phase = Phase::Idle;
                self.peer = None;
                Received::default()
            }
            ToRobot::VersionRequest => reply(FromRobot::Version(VERSION)),
            ToRobot::PositionRequest => reply(FromRobot::Position(CommandPosition {
                timestamp_ms: self.timestamp_ms(),
                cartesian: wire::pose_to_wire(&self.flange()),
                joints_deg: wire::joints_to_wire(&self.joints),
            })),
            ToRobot::LimitRequest(req) => {
                match self
                    .tables
                    .iter()
                    .find(|t| t.axis == req.axis && t.kind == req.kind)
                {
                    Some(t) => reply(FromRobot::LimitTable(*t)),
                    None => Received::default(),
                }
            }
            ToRobot::Command(cmd) => self.command(cmd),
        }
    }

    /// One interpolation cycle: executes the next buffered command and returns the status
    /// for the peer (none while idle).
    pub fn tick(&mut self) -> Option<(SocketAddr, Status)> {
        let peer = self.peer?;
        let mut executed = None;
        if self.phase == Phase::Streaming {
            match self.buffer.tick().and_then(|cmd| match cmd {
                Some(cmd) => self.execute(&cmd).map(|_| Some(cmd)),
                None => Ok(None),
            }) {
                Ok(cmd) => executed = cmd,
                Err(alarm) => self.fault(alarm),
            }
            if self.buffer.is_ended() && self.phase == Phase::Streaming {
                self.phase = Phase::Finished;
            }
        }
        self.seq = self.seq.wrapping_add(1);
        self.cycles += 1;
        self.buffer.status_sent(self.seq);
        self.stats.statuses += 1;

        let mut flags = StatusFlags::SYSTEM_READY;
        if self.phase == Phase::Streaming {
            flags |= StatusFlags::READY;
            if self.buffer.is_draining() {
                flags |= StatusFlags::IN_MOTION;
            }
        }
        if self.buffer.any_received() {
            flags |= StatusFlags::COMMAND_RECEIVED;
        }
        let flange = self.flange();
        let status = Status {
            seq: self.seq,
            flags: StatusFlags(flags),
            timestamp_ms: self.timestamp_ms(),
            cartesian: wire::pose_to_wire(&flange),
            joints_deg: wire::joints_to_wire(&self.joints),
            ..Status::default()
        };
        let cycle = Cycle {
            seq: self.seq,
            time: self.cycles as f64 * self.cfg.cycle.as_secs_f64(),
            executed,
            joints: self.joints,
            flange,
            phase: self.phase,
        };
        if let Some(hook) = &mut self.hook {
            hook(&cycle);
        }
        Some((peer, status))
    }

    fn begin(&mut self, peer: SocketAddr) {
        // Start from exactly what the status reports, so the client's mirror and this
        // controller check the first command from the same position.
        self.joints = wire::joints_from_wire(&wire::joints_to_wire(&self.joints));
        self.motion = MotionCheck::at_rest(self.checked, self.cfg.cycle.as_secs_f64(), self.joints);
        self.buffer = CommandBuffer::new(self.cfg.start_depth, self.cfg.capacity);
        self.phase = Phase::Streaming;
        self.last_alarm = None;
        self.peer = Some(peer);
        self.seq = 0;
    }

    fn command(&mut self, cmd: Command) -> Received {
        if self.phase != Phase::Streaming {
            return Received::default();
        }
        self.stats.commands += 1;
        match self.buffer.push(cmd) {
            Ok(_) => Received {
                reply: None,
                step: cmd.seq == self.seq,
            },
            Err(alarm) => {
                self.fault(alarm);
                // The client learns of it from the next status, at once in lock-step.
                Received {
                    reply: None,
                    step: true,
                }
            }
        }
    }

    /// Stops the robot where it is: no further command is executed.
    fn fault(&mut self, alarm: Alarm) {
        self.phase = Phase::Faulted(alarm);
        self.last_alarm = Some(alarm);
    }

    fn execute(&mut self, cmd: &Command) -> Result<(), Alarm> {
        let q = rules::command_joints(cmd, &self.motion.joints())?;
        self.motion = self.motion.step(q)?;
        self.joints = q;
        Ok(())
    }

    /// Controller time in ms, at its 2 ms resolution.
    fn timestamp_ms(&self) -> u32 {
        ((self.cycles as u128 * self.cfg.cycle.as_micros() / 1000) as u32) & !1
    }
}

/// How the virtual controller's cycles are timed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// A status every cycle of wall time.
    RealTime,
    /// The next status as soon as the newest one is answered; with no answer, one per
    /// `watchdog` of wall time, so a silent client still meets its dry-buffer fault.
    LockStep { watchdog: Duration },
}

impl Clock {
    pub const LOCK_STEP: Clock = Clock::LockStep {
        watchdog: Duration::from_millis(500),
    };
}

/// A [`VirtualFanuc`] on a UDP socket: one thread receives, one keeps the clock.
///
/// The clock thread sleeps (`nanosleep`, precise) rather than waiting on a socket timeout,
/// which the kernel rounds up to its tick and which made whole cycles late.
pub struct Server {
    robot: Arc<Mutex<VirtualFanuc>>,
    stop: Arc<AtomicBool>,
    addr: SocketAddr,
    threads: Vec<JoinHandle<io::Result<()>>>,
}

/// The default address: the controller's port on loopback.
pub fn default_addr() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], PORT))
}

/// What both threads share.
struct Shared {
    socket: UdpSocket,
    robot: Arc<Mutex<VirtualFanuc>>,
    stop: Arc<AtomicBool>,
    clock: Clock,
    /// When the last cycle ran, for the lock-step watchdog.
    last_tick: Mutex<Instant>,
}

impl Shared {
    fn robot(&self) -> MutexGuard<'_, VirtualFanuc> {
        lock(&self.robot)
    }

    /// Runs a cycle and sends its status while still holding the robot, so statuses from
    /// the two threads leave in sequence order.
    fn tick(&self, robot: &mut VirtualFanuc) -> io::Result<()> {
        *lock(&self.last_tick) = Instant::now();
        match robot.tick() {
            Some((peer, status)) => send(&self.socket, &FromRobot::Status(status), peer),
            None => Ok(()),
        }
    }
}

/// A hook that panicked poisons the lock; the state is still worth reading.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Server {
    /// Binds `addr` (port 0 picks one) and starts serving `robot`.
    pub fn spawn(addr: SocketAddr, clock: Clock, robot: VirtualFanuc) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        // Only so the receiver notices a shutdown; timing comes from the clock thread.
        socket.set_read_timeout(Some(POLL))?;
        let addr = socket.local_addr()?;
        let robot = Arc::new(Mutex::new(robot));
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Shared {
            socket,
            robot: robot.clone(),
            stop: stop.clone(),
            clock,
            last_tick: Mutex::new(Instant::now()),
        });
        let mut threads = Vec::with_capacity(2);
        for (name, run) in [
            (
                "virtual-fanuc-rx",
                receive_loop as fn(&Shared) -> io::Result<()>,
            ),
            ("virtual-fanuc-clock", clock_loop),
        ] {
            let shared = shared.clone();
            let spawned = std::thread::Builder::new()
                .name(name.into())
                .spawn(move || run(&shared));
            match spawned {
                Ok(t) => threads.push(t),
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    return Err(e);
                }
            }
        }
        Ok(Self {
            robot,
            stop,
            addr,
            threads,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The controller, to read (or drive) between cycles.
    pub fn robot(&self) -> MutexGuard<'_, VirtualFanuc> {
        lock(&self.robot)
    }

    /// Stops both threads and returns how they ended.
    pub fn shutdown(mut self) -> io::Result<()> {
        self.halt()
    }

    fn halt(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        let mut result = Ok(());
        for t in self.threads.drain(..) {
            let ended = t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("virtual FANUC thread panicked")));
            result = result.and(ended);
        }
        result
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.halt();
    }
}

/// How often the threads look at the stop flag when nothing else wakes them.
const POLL: Duration = Duration::from_millis(20);

fn receive_loop(shared: &Shared) -> io::Result<()> {
    let mut buf = [0u8; 1500];
    while !shared.stop.load(Ordering::Relaxed) {
        let (n, from) = match shared.socket.recv_from(&mut buf) {
            Ok(got) => got,
            // Timeout, a signal, or a port unreachable from a client that went away.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        | io::ErrorKind::ConnectionRefused
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut robot = shared.robot();
        let received = robot.receive(&buf[..n], from);
        if let Some(reply) = received.reply {
            send(&shared.socket, &reply, from)?;
        }
        if received.step && matches!(shared.clock, Clock::LockStep { .. }) {
            shared.tick(&mut robot)?;
            while robot.is_finishing() {
                shared.tick(&mut robot)?;
            }
        }
    }
    Ok(())
}

fn clock_loop(shared: &Shared) -> io::Result<()> {
    let cycle = shared.robot().config().cycle;
    let mut next = Instant::now() + cycle;
    while !shared.stop.load(Ordering::Relaxed) {
        match shared.clock {
            Clock::RealTime => {
                let now = Instant::now();
                if now < next {
                    std::thread::sleep((next - now).min(POLL));
                    continue;
                }
                shared.tick(&mut shared.robot())?;
                // After a stall, drop the missed cycles rather than send them in a burst.
                next += cycle;
                if next <= now {
                    next = now + cycle;
                }
            }
            Clock::LockStep { watchdog } => {
                std::thread::sleep(POLL.min(watchdog));
                let mut robot = shared.robot();
                if lock(&shared.last_tick).elapsed() >= watchdog {
                    shared.tick(&mut robot)?;
                }
            }
        }
    }
    Ok(())
}

fn send(socket: &UdpSocket, packet: &FromRobot, to: SocketAddr) -> io::Result<()> {
    match socket.send_to(packet.encode().as_bytes(), to) {
        Ok(_) => Ok(()),
        // The client is gone; the controller carries on (and faults when its buffer dries).
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use host::stream_motion::wire::DataStyle;

    fn client() -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], 50000))
    }

    fn cmd(seq: u32, target: [f32; 9]) -> Vec<u8> {
        ToRobot::Command(Command::motion(seq, DataStyle::Joint, target, false))
            .encode()
            .as_bytes()
            .to_vec()
    }

    fn started(cfg: Config) -> (VirtualFanuc, Status) {
        let mut robot = VirtualFanuc::new(cfg);
        let start = ToRobot::Start.encode();
        assert!(robot.receive(start.as_bytes(), client()).step);
        let (_, status) = robot.tick().expect("streaming");
        (robot, status)
    }

    #[test]
    fn holds_still_until_the_start_depth_then_executes_in_order() {
        let (mut robot, first) = started(Config::default());
        assert_eq!(first.seq, 1);
        assert!(first.flags.ready() && !first.flags.in_motion());
        let home = first.joints_deg;
        let mut moved = Vec::new();
        for seq in 1..=6 {
            let mut target = home;
            target[0] += seq as f32 * 1e-4;
            assert!(robot.receive(&cmd(seq, target), client()).step);
            let (_, s) = robot.tick().unwrap();
            moved.push(s.joints_deg[0] - home[0]);
        }
        // Depth 3: the first command runs on the cycle after the third arrives.
        assert_eq!(moved[..2], [0.0, 0.0]);
        assert!(moved[2] > 0.0 && moved[3] > moved[2]);
        assert_eq!(robot.phase(), Phase::Streaming);
    }

    #[test]
    fn each_fault_stops_the_robot_with_its_reason() {
        // Out of sequence: answering a status twice.
        let (mut robot, s) = started(Config::default());
        let home = s.joints_deg;
        robot.receive(&cmd(1, home), client());
        robot.receive(&cmd(1, home), client());
        assert_eq!(
            robot.alarm(),
            Some(Alarm::OutOfSequence {
                seq: 1,
                last: Some(1)
            })
        );
        let (_, s) = robot.tick().unwrap();
        assert!(!s.flags.ready());

        // Dry buffer: commands stop coming once motion has started.
        let (mut robot, _) = started(Config::default());
        for seq in 1..=3 {
            robot.receive(&cmd(seq, home), client());
            robot.tick();
        }
        for _ in 0..3 {
            robot.tick();
        }
        assert_eq!(robot.alarm(), Some(Alarm::ReceiveIntervalOver));

        // Velocity: a 10° step in one cycle, with the start depth at one.
        let cfg = Config {
            start_depth: 1,
            ..Config::default()
        };
        let (mut robot, _) = started(cfg);
        let mut far = home;
        far[2] += 10.0;
        robot.receive(&cmd(1, far), client());
        robot.tick();
        assert_eq!(robot.alarm(), Some(Alarm::Velocity { axis: 3 }));
        assert_eq!(robot.joints()[2], wire::joints_from_wire(&home)[2]);
    }

    #[test]
    fn only_the_client_that_started_may_command() {
        let (mut robot, s) = started(Config::default());
        let other = SocketAddr::from(([127, 0, 0, 1], 50001));
        robot.receive(&cmd(1, s.joints_deg), other);
        robot.receive(&[1, 2, 3], client());
        assert_eq!(robot.stats().foreign, 1);
        assert_eq!(robot.stats().malformed, 1);
        assert_eq!(robot.stats().commands, 0);
    }
}
