//! The PC end: a blocking Stream Motion client for the insertion controller.
//!
//! ```text
//!  Idle ──start()──▶ Streaming ──send(.., last=true)──▶ Finishing ──robot done──▶ Finished
//!                       │  next_status() / send() each cycle                         │
//!                       └───────── any fault: Stop sent ─▶ Faulted(RobotFault) ◀─────┘
//! ```
//!
//! Each cycle: [`Client::next_status`] returns the robot's status, [`Client::send`] answers it
//! with exactly one command carrying its sequence number. The client runs the controller's
//! own rules ([`super::rules`]) as a mirror, so it never sends a command the robot would fault
//! on: it stops instead, and reports the same [`Alarm`] the robot would. Every fault (link,
//! mirror, robot, socket) sends a stop packet and leaves the client `Faulted`; no command
//! follows a fault.

use core::fmt;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;

use super::rules::{
    self, Alarm, BUFFER_CAPACITY, CommandBuffer, DEFAULT_START_DEPTH, JointLimits, MotionCheck,
};
use super::wire::{
    self, Command, DataStyle, FromRobot, LimitKind, LimitRequest, PORT, Status, ToRobot,
};

/// Where the robot is and how the link is judged.
#[derive(Clone, Copy, Debug)]
pub struct ClientConfig {
    /// The controller; only datagrams from exactly this address are accepted.
    pub robot: SocketAddr,
    /// Local address to bind.
    pub local: SocketAddr,
    /// Interpolation cycle (`$STMO.$COM_INT`).
    pub cycle: Duration,
    /// The controller's start depth; must match it for the mirror to agree.
    pub start_depth: usize,
    /// A status not arriving within this after the previous one is late.
    pub status_timeout: Duration,
    /// How long to wait for the first status or a limit table.
    pub reply_timeout: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            robot: SocketAddr::from(([127, 0, 0, 1], PORT)),
            local: SocketAddr::from(([0, 0, 0, 0], 0)),
            cycle: Duration::from_millis(8),
            start_depth: DEFAULT_START_DEPTH,
            // Three cycles: one late status is tolerated by the buffer, three are not.
            status_timeout: Duration::from_millis(24),
            reply_timeout: Duration::from_millis(500),
        }
    }
}

/// Why the client stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotFault {
    /// No status within the status timeout.
    Late {
        /// Sequence number of the last status accepted; `None` before the first.
        after_seq: Option<u32>,
    },
    /// Statuses were skipped.
    Lost {
        /// The sequence number that was due.
        expected: u32,
        /// The sequence number that arrived.
        got: u32,
    },
    /// The same status arrived twice.
    Duplicated {
        /// The repeated sequence number.
        seq: u32,
    },
    /// A status older than the last one arrived.
    OutOfOrder {
        /// The sequence number that was due.
        expected: u32,
        /// The sequence number that arrived.
        got: u32,
    },
    /// The controller's rules fault (the robot raises, or would raise, this alarm).
    Alarm(Alarm),
    /// The robot stopped taking commands for a reason the mirror did not foresee.
    RobotStopped {
        /// Sequence number of the first status without the ready bit.
        seq: u32,
    },
    /// The robot did not answer a start or a limit-table request.
    NoReply {
        /// What went unanswered: `"start"` or `"limit-table request"`.
        waiting_for: &'static str,
    },
    /// The API was used out of order (e.g. `send` with no status to answer).
    Misuse {
        /// Which call, in which state.
        what: &'static str,
    },
    /// The socket failed.
    Io {
        /// The socket error's kind.
        kind: io::ErrorKind,
    },
}

impl fmt::Display for RobotFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Late { after_seq } => write!(f, "status late after {after_seq:?}"),
            Self::Lost { expected, got } => {
                write!(f, "status lost: expected {expected}, got {got}")
            }
            Self::Duplicated { seq } => write!(f, "status {seq} duplicated"),
            Self::OutOfOrder { expected, got } => {
                write!(f, "status out of order: expected {expected}, got {got}")
            }
            Self::Alarm(a) => write!(f, "controller alarm: {a}"),
            Self::RobotStopped { seq } => write!(f, "robot stopped taking commands at {seq}"),
            Self::NoReply { waiting_for } => write!(f, "no reply to {waiting_for}"),
            Self::Misuse { what } => write!(f, "misuse: {what}"),
            Self::Io { kind } => write!(f, "socket error: {kind}"),
        }
    }
}

impl std::error::Error for RobotFault {}

/// Where the client is in a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// No session: before [`Client::start`] or after [`Client::stop`].
    Idle,
    /// Started: each status is answered with one command.
    Streaming,
    /// The last-data command is sent; the robot is finishing its buffer.
    Finishing,
    /// The robot executed the last-data command.
    Finished,
    /// Stopped on this fault: a stop packet was tried and no further command is sent.
    Faulted(RobotFault),
}

/// Counters of what the link delivered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Statuses received and checked.
    pub statuses: u64,
    /// Commands sent.
    pub commands: u64,
    /// Datagrams from any address but the robot's, dropped.
    pub foreign: u64,
    /// Datagrams from the robot that did not decode, dropped.
    pub malformed: u64,
    /// Well-formed packets that were not the one awaited, dropped.
    pub unexpected: u64,
}

/// A target for one cycle, SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// Flange pose in the robot's world frame.
    Cartesian(Isometry3<f64>),
    /// J1–J6, rad, FANUC convention.
    Joints([f64; 6]),
}

/// The blocking Stream Motion client: one UDP socket, one robot address, and the
/// controller's rules as a mirror.
pub struct Client {
    cfg: ClientConfig,
    socket: UdpSocket,
    state: State,
    limits: JointLimits,
    last_seq: Option<u32>,
    /// The newest status, until it is answered.
    pending: Option<Status>,
    buffer: CommandBuffer,
    motion: MotionCheck,
    stats: LinkStats,
    rx: [u8; 1500],
}

impl Client {
    /// Binds the local socket. Limits default to the LR Mate's until [`Self::fetch_limits`].
    pub fn bind(cfg: ClientConfig) -> io::Result<Self> {
        let socket = UdpSocket::bind(cfg.local)?;
        let limits = JointLimits::lr_mate_200id_7l();
        Ok(Self {
            cfg,
            socket,
            state: State::Idle,
            limits,
            last_seq: None,
            pending: None,
            buffer: CommandBuffer::new(cfg.start_depth, BUFFER_CAPACITY),
            motion: MotionCheck::at_rest(limits, cfg.cycle.as_secs_f64(), [0.0; 6]),
            stats: LinkStats::default(),
            rx: [0; 1500],
        })
    }

    /// Where the client is in its session.
    pub fn state(&self) -> State {
        self.state
    }
    /// What the link has delivered so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
    /// The joint limits every command is checked against.
    pub fn limits(&self) -> JointLimits {
        self.limits
    }
    /// The local socket's address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Asks for the velocity, acceleration and jerk tables of J1–J6 and checks every later
    /// command against them. Call before [`Self::start`].
    pub fn fetch_limits(&mut self) -> Result<JointLimits, RobotFault> {
        if matches!(self.state, State::Streaming | State::Finishing) {
            return self.fail(RobotFault::Misuse {
                what: "fetch_limits while streaming",
            });
        }
        let mut tables = Vec::with_capacity(18);
        for axis in 1..=6 {
            for kind in LimitKind::ALL {
                let table = self.request(
                    ToRobot::LimitRequest(LimitRequest { axis, kind }),
                    |p| match p {
                        FromRobot::LimitTable(t) if t.axis == axis && t.kind == kind => Some(*t),
                        _ => None,
                    },
                )?;
                tables.push(table);
            }
        }
        match JointLimits::from_tables(&tables) {
            Some(limits) => {
                self.limits = limits;
                Ok(limits)
            }
            None => self.fail(RobotFault::NoReply {
                waiting_for: "limit tables",
            }),
        }
    }

    /// Starts a session: sends start and returns the first status, to be answered.
    pub fn start(&mut self) -> Result<Status, RobotFault> {
        if matches!(self.state, State::Streaming | State::Finishing) {
            return self.fail(RobotFault::Misuse {
                what: "start while streaming",
            });
        }
        // Statuses of an earlier session (sent before the robot took our stop: not
        // ready, its motion over) are not this session's first: those queued are dropped
        // unread, and one still in flight is skipped for a ready one. A robot that
        // answers the start only with not-ready statuses has refused it: the last of
        // them is taken, and faults below as a stopped robot.
        self.discard_queued()?;
        let mut refused = None;
        let first = match self.request(ToRobot::Start, |p| match p {
            FromRobot::Status(s) if s.flags.ready() => Some(*s),
            FromRobot::Status(s) => {
                refused = Some(*s);
                None
            }
            _ => None,
        }) {
            Ok(first) => first,
            Err(fault) => match refused {
                Some(s) => s,
                None => return Err(fault),
            },
        };
        self.buffer = CommandBuffer::new(self.cfg.start_depth, BUFFER_CAPACITY);
        let q = wire::joints_from_wire(&first.joints_deg);
        self.motion = MotionCheck::at_rest(self.limits, self.cfg.cycle.as_secs_f64(), q);
        self.state = State::Streaming;
        self.last_seq = None;
        self.accept(first)
    }

    /// Waits for the next status; any loss, lateness, repetition or reordering is a fault.
    pub fn next_status(&mut self) -> Result<Status, RobotFault> {
        if !matches!(self.state, State::Streaming | State::Finishing) {
            return self.fail(RobotFault::Misuse {
                what: "next_status while not streaming",
            });
        }
        let deadline = Instant::now() + self.cfg.status_timeout;
        let status = loop {
            match self.recv(deadline)? {
                Some(FromRobot::Status(s)) => break s,
                Some(_) => self.stats.unexpected += 1,
                None => {
                    return self.fail(RobotFault::Late {
                        after_seq: self.last_seq,
                    });
                }
            }
        };
        self.accept(status)
    }

    /// Answers the newest status with `target`; `last` marks the final command.
    pub fn send(&mut self, target: Target, last: bool) -> Result<(), RobotFault> {
        if self.buffer.depth() == 0 && !self.buffer.is_draining() {
            // Before the first command the robot is not moving: statuses that came while
            // the controller set up need no answer. Answer the newest, so that a slow
            // set-up does not become a burst of commands that overflows its buffer.
            self.catch_up()?;
        }
        let Some(status) = self.pending.filter(|_| self.state == State::Streaming) else {
            return self.fail(RobotFault::Misuse {
                what: "send with no status to answer",
            });
        };
        let (style, values) = match target {
            Target::Cartesian(pose) => (DataStyle::Cartesian, wire::pose_to_wire(&pose)),
            Target::Joints(q) => (DataStyle::Joint, wire::joints_to_wire(&q)),
        };
        let cmd = Command::motion(status.seq, style, values, last);
        // The robot's checks, on the very bytes it will receive.
        let checked = rules::command_joints(&cmd, &self.motion.joints())
            .and_then(|q| self.motion.step(q))
            .and_then(|next| self.buffer.push(cmd).map(|_| next));
        let next = match checked {
            Ok(next) => next,
            Err(alarm) => return self.fail(RobotFault::Alarm(alarm)),
        };
        if let Err(e) = self
            .socket
            .send_to(ToRobot::Command(cmd).encode().as_bytes(), self.cfg.robot)
        {
            return self.fail(RobotFault::Io { kind: e.kind() });
        }
        self.pending = None;
        self.motion = next;
        self.stats.commands += 1;
        if last {
            self.state = State::Finishing;
        }
        Ok(())
    }

    /// Ends the session with a stop packet.
    pub fn stop(&mut self) -> io::Result<()> {
        self.pending = None;
        if !matches!(self.state, State::Faulted(_)) {
            self.state = State::Idle;
        }
        self.socket
            .send_to(ToRobot::Stop.encode().as_bytes(), self.cfg.robot)
            .map(|_| ())
    }

    /// Checks a status against the last one and the mirror, and makes it the one to answer.
    fn accept(&mut self, s: Status) -> Result<Status, RobotFault> {
        self.stats.statuses += 1;
        if let Some(last) = self.last_seq {
            let expected = last.wrapping_add(1);
            let fault = if s.seq == last {
                Some(RobotFault::Duplicated { seq: s.seq })
            } else if s.seq.wrapping_sub(expected) as i32 > 0 {
                Some(RobotFault::Lost {
                    expected,
                    got: s.seq,
                })
            } else if s.seq != expected {
                Some(RobotFault::OutOfOrder {
                    expected,
                    got: s.seq,
                })
            } else {
                None
            };
            if let Some(fault) = fault {
                return self.fail(fault);
            }
        }
        self.last_seq = Some(s.seq);
        // The robot ran this cycle just before sending the status; so does the mirror.
        if let Err(alarm) = self.buffer.tick() {
            return self.fail(RobotFault::Alarm(alarm));
        }
        self.buffer.status_sent(s.seq);
        if self.state == State::Finishing && self.buffer.is_ended() {
            self.state = State::Finished;
            self.pending = None;
            return Ok(s);
        }
        if !s.flags.ready() {
            return self.fail(RobotFault::RobotStopped { seq: s.seq });
        }
        if self.state == State::Streaming {
            self.pending = Some(s);
        }
        Ok(s)
    }

    /// Sends `packet` and waits for the reply `pick` accepts, resending a few times.
    fn request<T>(
        &mut self,
        packet: ToRobot,
        mut pick: impl FnMut(&FromRobot) -> Option<T>,
    ) -> Result<T, RobotFault> {
        const TRIES: u32 = 3;
        let datagram = packet.encode();
        for _ in 0..TRIES {
            if let Err(e) = self.socket.send_to(datagram.as_bytes(), self.cfg.robot) {
                return self.fail(RobotFault::Io { kind: e.kind() });
            }
            let deadline = Instant::now() + self.cfg.reply_timeout / TRIES;
            while let Some(p) = self.recv(deadline)? {
                match pick(&p) {
                    Some(reply) => return Ok(reply),
                    None => self.stats.unexpected += 1,
                }
            }
        }
        let waiting_for = match packet {
            ToRobot::Start => "start",
            _ => "limit-table request",
        };
        self.fail(RobotFault::NoReply { waiting_for })
    }

    /// Takes every status already queued, in order (the newest becomes the one to answer).
    fn catch_up(&mut self) -> Result<(), RobotFault> {
        for st in self.queued()? {
            self.accept(st)?;
        }
        Ok(())
    }

    /// Drops every datagram already queued on the socket (statuses counted as unexpected).
    fn discard_queued(&mut self) -> Result<(), RobotFault> {
        let dropped = self.queued()?.len() as u64;
        self.stats.unexpected += dropped;
        Ok(())
    }

    /// The robot's statuses already queued on the socket, read without waiting; every
    /// other datagram counted as `recv` counts it (a stranger's, a malformed one,
    /// another packet).
    fn queued(&mut self) -> Result<Vec<Status>, RobotFault> {
        if let Err(e) = self.socket.set_nonblocking(true) {
            return self.fail(RobotFault::Io { kind: e.kind() });
        }
        let mut statuses = Vec::new();
        while let Ok((n, from)) = self.socket.recv_from(&mut self.rx) {
            if from != self.cfg.robot {
                self.stats.foreign += 1;
                continue;
            }
            match FromRobot::decode(&self.rx[..n]) {
                Ok(FromRobot::Status(st)) => statuses.push(st),
                Ok(_) => self.stats.unexpected += 1,
                Err(_) => self.stats.malformed += 1,
            }
        }
        if let Err(e) = self.socket.set_nonblocking(false) {
            return self.fail(RobotFault::Io { kind: e.kind() });
        }
        Ok(statuses)
    }

    /// The next well-formed packet from the robot before `deadline`, or `None` at the deadline.
    fn recv(&mut self, deadline: Instant) -> Result<Option<FromRobot>, RobotFault> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Err(e) = self.socket.set_read_timeout(Some(left)) {
                return self.fail(RobotFault::Io { kind: e.kind() });
            }
            match self.socket.recv_from(&mut self.rx) {
                Ok((_, from)) if from != self.cfg.robot => self.stats.foreign += 1,
                Ok((n, _)) => match FromRobot::decode(&self.rx[..n]) {
                    Ok(p) => return Ok(Some(p)),
                    Err(_) => self.stats.malformed += 1,
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None);
                }
                // A port-unreachable from an earlier send; the robot may simply not be up yet.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return self.fail(RobotFault::Io { kind: e.kind() }),
            }
        }
    }

    /// The one way out on a fault: a stop packet, then no more commands.
    fn fail<T>(&mut self, fault: RobotFault) -> Result<T, RobotFault> {
        // Best effort: a stop that cannot be sent leaves the robot to its own dry-buffer stop.
        let _ = self
            .socket
            .send_to(ToRobot::Stop.encode().as_bytes(), self.cfg.robot);
        self.pending = None;
        self.state = State::Faulted(fault);
        Err(fault)
    }
}
