//! Stream Motion over loopback UDP: the PC client against the virtual FANUC, each fault
//! provoked and reported the same way at both ends, and `fanuc_ucl`'s driver (a client none
//! of us wrote) against the virtual FANUC.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use host::stream_motion::profile::{Bounds, LinearMove};
use host::stream_motion::wire::{
    self, Command, DataStyle, FromRobot, Status, StatusFlags, ToRobot,
};
use host::stream_motion::{Alarm, Client, ClientConfig, JointLimits, RobotFault, State, Target};
use integration::{Peer, port_60015};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use tools::devices::virtual_fanuc::{Clock, Config, Phase, Server, VirtualFanuc};

const DT: f64 = 0.008;

fn loopback() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

fn serve(clock: Clock, cfg: Config) -> Server {
    Server::spawn(loopback(), clock, VirtualFanuc::new(cfg)).expect("virtual FANUC")
}

fn client_of(robot: SocketAddr, cfg: &Config) -> Client {
    Client::bind(ClientConfig {
        robot,
        local: loopback(),
        cycle: cfg.cycle,
        start_depth: cfg.start_depth,
        // Failure guards only: the tests wait on behaviour, not on time.
        status_timeout: Duration::from_secs(5),
        reply_timeout: Duration::from_secs(5),
    })
    .expect("client")
}

/// Streams `mv` a point per cycle, last-data on the final one, until the robot has executed
/// it; returns the number of commands.
fn stream_move(c: &mut Client, mv: &LinearMove) -> u32 {
    let cycles = (mv.duration() / DT).ceil() as u32;
    for k in 1..=cycles {
        c.send(Target::Cartesian(mv.at(k as f64 * DT)), k == cycles)
            .expect("every command within the limits");
        c.next_status().expect("status");
    }
    while c.state() == State::Finishing {
        c.next_status().expect("status while finishing");
    }
    assert_eq!(c.state(), State::Finished);
    cycles
}

#[test]
fn jerk_limited_cartesian_move_reaches_its_target() {
    let cfg = Config::default();
    let server = serve(Clock::LOCK_STEP, cfg);
    let mut c = client_of(server.local_addr(), &cfg);
    assert_eq!(
        c.fetch_limits().expect("limits"),
        server.robot().config().limits_as_sent()
    );
    let first = c.start().expect("start");
    let home = wire::pose_from_wire(&first.cartesian);
    let target = Translation3::new(0.05, -0.03, -0.04)
        * home
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
    let linear = Bounds {
        speed: 0.25,
        acceleration: 1.0,
        jerk: 10.0,
    };
    let angular = Bounds {
        speed: 1.0,
        acceleration: 4.0,
        jerk: 40.0,
    };
    let mv = LinearMove::new(home, target, linear, angular);
    let cycles = stream_move(&mut c, &mv);
    let robot = server.robot();
    assert_eq!(robot.phase(), Phase::Finished);
    let reached = robot.flange();
    assert!((reached.translation.vector - target.translation.vector).norm() < 1e-5);
    assert!(reached.rotation.angle_to(&target.rotation) < 1e-5);
    assert_eq!(robot.stats().commands, u64::from(cycles));
    let _ = c.stop();
}

/// A cycle as recorded: sequence number, controller time, commanded joints.
type Recorded = (u32, f64, [f64; 6]);

/// One lock-step run of a Cartesian move: every cycle the robot ran.
fn lock_step_run() -> Vec<Recorded> {
    let cfg = Config::default();
    let mut robot = VirtualFanuc::new(cfg);
    let cycles: Arc<Mutex<Vec<Recorded>>> = Arc::default();
    let record = cycles.clone();
    robot.set_hook(move |c| record.lock().expect("lock").push((c.seq, c.time, c.joints)));
    let server = Server::spawn(loopback(), Clock::LOCK_STEP, robot).expect("virtual FANUC");
    let mut c = client_of(server.local_addr(), &cfg);
    let first = c.start().expect("start");
    let home = wire::pose_from_wire(&first.cartesian);
    let b = Bounds {
        speed: 0.2,
        acceleration: 1.0,
        jerk: 10.0,
    };
    let mv = LinearMove::new(home, Translation3::new(0.0, 0.04, 0.02) * home, b, b);
    stream_move(&mut c, &mv);
    let _ = c.stop();
    server.shutdown().expect("shutdown");
    cycles.lock().expect("lock").clone()
}

#[test]
fn lock_step_runs_are_identical() {
    let a = lock_step_run();
    let b = lock_step_run();
    assert!(a.len() > 50, "the move took {} cycles", a.len());
    // Bit for bit: the clock is the cycle count, not the wall.
    assert_eq!(a, b);
    assert!(a.windows(2).all(|w| w[1].0 == w[0].0 + 1));
}

/// Limits as the client learns them from the tables (f32 on the wire).
trait AsSent {
    fn limits_as_sent(&self) -> JointLimits;
}
impl AsSent for Config {
    fn limits_as_sent(&self) -> JointLimits {
        let tables: Vec<_> = (1..=6)
            .flat_map(|axis| {
                wire::LimitKind::ALL
                    .map(|k| self.limits.table(axis, k, self.cycle.as_millis() as u32))
            })
            .collect();
        JointLimits::from_tables(&tables).expect("all tables")
    }
}

/// A J2 step from rest that breaks exactly one limit (velocity, acceleration or jerk).
fn violating_steps(limits: &JointLimits) -> [(f64, Alarm); 3] {
    let axis = 1;
    [
        (
            2.0 * limits.velocity[axis] * DT,
            Alarm::Velocity { axis: 2 },
        ),
        (
            5.0 * limits.acceleration[axis] * DT * DT,
            Alarm::Acceleration { axis: 2 },
        ),
        (
            3.0 * limits.jerk[axis] * DT.powi(3),
            Alarm::Jerk { axis: 2 },
        ),
    ]
}

#[test]
fn limit_faults_are_reported_the_same_by_client_and_robot() {
    let cfg = Config::default();
    for (step, alarm) in violating_steps(&cfg.limits_as_sent()) {
        // The client refuses the command, stops cleanly, and the robot never moves.
        let server = serve(Clock::LOCK_STEP, cfg);
        let mut c = client_of(server.local_addr(), &cfg);
        c.fetch_limits().expect("limits");
        let first = c.start().expect("start");
        let mut q = wire::joints_from_wire(&first.joints_deg);
        let home = q;
        q[1] += step;
        assert_eq!(
            c.send(Target::Joints(q), false),
            Err(RobotFault::Alarm(alarm))
        );
        assert_eq!(c.state(), State::Faulted(RobotFault::Alarm(alarm)));
        let deadline = Instant::now() + Duration::from_secs(5);
        while server.robot().phase() != Phase::Idle && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(server.robot().phase(), Phase::Idle, "stop packet received");
        assert_eq!(server.robot().stats().commands, 0);
        assert_eq!(server.robot().last_alarm(), None);
        assert_eq!(server.robot().joints(), home);

        // A client without the mirror sends it anyway: the robot raises the same alarm.
        let server = serve(Clock::LOCK_STEP, cfg);
        let rogue = Peer::new();
        rogue.send_to_robot(ToRobot::Start, server.local_addr());
        let mut status = rogue.recv_status();
        let mut target = status.joints_deg;
        target[1] = (f64::from(target[1]).to_radians() + step).to_degrees() as f32;
        for _ in 0..cfg.start_depth {
            let cmd = Command::motion(status.seq, DataStyle::Joint, target, false);
            rogue.send_to_robot(ToRobot::Command(cmd), server.local_addr());
            status = rogue.recv_status();
        }
        assert!(!status.flags.ready(), "the robot says it stopped");
        assert_eq!(server.robot().alarm(), Some(alarm));
    }
}

#[test]
fn dry_buffer_is_reported_as_receive_interval_over_by_both_ends() {
    // Real-time clock, slow cycle: the robot drains its buffer whether answered or not.
    let cfg = Config {
        cycle: Duration::from_millis(40),
        ..Config::default()
    };
    let server = serve(Clock::RealTime, cfg);
    let mut c = client_of(server.local_addr(), &cfg);
    let first = c.start().expect("start");
    let hold = Target::Joints(wire::joints_from_wire(&first.joints_deg));
    for _ in 0..cfg.start_depth {
        c.send(hold, false).expect("hold");
        c.next_status().expect("status");
    }
    // Stop answering; the mirror sees the buffer run dry on the same cycle as the robot.
    let fault = loop {
        match c.next_status() {
            Ok(_) => continue,
            Err(f) => break f,
        }
    };
    assert_eq!(fault, RobotFault::Alarm(Alarm::ReceiveIntervalOver));
    // The robot raised it on that cycle, before the client's stop idled it.
    assert_eq!(
        server.robot().last_alarm(),
        Some(Alarm::ReceiveIntervalOver)
    );
}

#[test]
fn out_of_sequence_command_stops_the_robot() {
    let cfg = Config::default();
    let server = serve(Clock::LOCK_STEP, cfg);
    let rogue = Peer::new();
    rogue.send_to_robot(ToRobot::Start, server.local_addr());
    let status = rogue.recv_status();
    let cmd = Command::motion(status.seq, DataStyle::Joint, status.joints_deg, false);
    rogue.send_to_robot(ToRobot::Command(cmd), server.local_addr());
    let next = rogue.recv_status();
    assert!(next.flags.ready());
    // The same sequence number again: the robot faults and says so in its next status.
    rogue.send_to_robot(ToRobot::Command(cmd), server.local_addr());
    let after = rogue.recv_status();
    assert!(!after.flags.ready());
    assert_eq!(
        server.robot().alarm(),
        Some(Alarm::OutOfSequence {
            seq: status.seq,
            last: Some(status.seq)
        })
    );
}

/// A fake robot that answers start with `script` statuses, one per command received.
fn run_fake_robot(script: &[(u32, bool)]) -> (RobotFault, Vec<ToRobot>, Client) {
    let robot = Peer::new();
    let mut c = Client::bind(ClientConfig {
        robot: robot.addr(),
        local: loopback(),
        status_timeout: Duration::from_millis(300),
        reply_timeout: Duration::from_secs(5),
        ..ClientConfig::default()
    })
    .expect("client");
    let script = script.to_vec();
    let fake = std::thread::spawn(move || {
        let (start, from) = robot.recv_as_robot();
        assert_eq!(start, ToRobot::Start);
        // A stranger's status must be dropped and counted, not taken.
        let stranger = Peer::new();
        stranger.send_to_client(FromRobot::Status(status(99, true)), from);
        let mut seen = Vec::new();
        for (seq, ready) in script {
            robot.send_to_client(FromRobot::Status(status(seq, ready)), from);
            let (p, _) = robot.recv_as_robot();
            seen.push(p);
            if p == ToRobot::Stop {
                break;
            }
        }
        seen
    });
    let fault = hold_until_fault(&mut c);
    let seen = fake.join().expect("fake robot");
    (fault, seen, c)
}

/// Starts and answers every status by holding position, until a fault.
fn hold_until_fault(c: &mut Client) -> RobotFault {
    let hold = Target::Joints(HOME);
    let mut status = c.start();
    loop {
        if let Err(f) = status.and_then(|_| c.send(hold, false)) {
            return f;
        }
        status = c.next_status();
    }
}

const HOME: [f64; 6] = [0.0, 0.0, 0.0, 0.0, -core::f64::consts::FRAC_PI_2, 0.0];

fn status(seq: u32, ready: bool) -> Status {
    let mut flags = StatusFlags::SYSTEM_READY;
    if ready {
        flags |= StatusFlags::READY;
    }
    Status {
        seq,
        flags: StatusFlags(flags),
        joints_deg: wire::joints_to_wire(&HOME),
        ..Status::default()
    }
}

#[test]
fn client_stops_cleanly_on_lost_late_duplicated_out_of_order_or_stopped_statuses() {
    let cases: [(&[(u32, bool)], RobotFault); 5] = [
        (&[(1, true), (1, true)], RobotFault::Duplicated { seq: 1 }),
        (
            &[(1, true), (3, true)],
            RobotFault::Lost {
                expected: 2,
                got: 3,
            },
        ),
        (
            &[(1, true), (2, true), (1, true)],
            RobotFault::OutOfOrder {
                expected: 3,
                got: 1,
            },
        ),
        (
            &[(1, true), (2, false)],
            RobotFault::RobotStopped { seq: 2 },
        ),
        // The fake robot goes silent after the first answer.
        (&[(1, true)], RobotFault::Late { after_seq: Some(1) }),
    ];
    for (script, expected) in cases {
        let (fault, seen, c) = run_fake_robot(script);
        assert_eq!(fault, expected);
        assert_eq!(c.state(), State::Faulted(expected));
        // Every status before the fault was answered once with its own sequence number,
        // and the fault itself was answered with a stop, never a command.
        let answered = match expected {
            RobotFault::Late { .. } => script.len(),
            _ => script.len() - 1,
        };
        for (i, p) in seen.iter().take(answered).enumerate() {
            match p {
                ToRobot::Command(cmd) => assert_eq!(cmd.seq, script[i].0),
                other => panic!("expected a command, got {other:?}"),
            }
        }
        if !matches!(expected, RobotFault::Late { .. }) {
            assert_eq!(seen.last(), Some(&ToRobot::Stop), "{expected:?}");
        }
        assert_eq!(c.stats().foreign, 1, "the stranger's status was dropped");
    }
}

/// Found running `pegctl run` against `cellsim` in real time: the statuses a robot sent
/// before it took the last session's stop (not ready, the motion finished) were still
/// queued when the next session started, and the first of them was taken as the new
/// session's first status (the retract then stopped as "robot stopped"). A new session
/// drops what is queued before it sends its start.
#[test]
fn a_new_session_does_not_take_the_last_sessions_queued_statuses() {
    let robot = Peer::new();
    let mut c = Client::bind(ClientConfig {
        robot: robot.addr(),
        local: loopback(),
        reply_timeout: Duration::from_secs(5),
        ..ClientConfig::default()
    })
    .expect("client");
    let client = c.local_addr().expect("bound");
    for seq in 570..573 {
        robot.send_to_client(FromRobot::Status(status(seq, false)), client);
    }
    std::thread::sleep(Duration::from_millis(50));
    let fake = std::thread::spawn(move || {
        let (start, from) = robot.recv_as_robot();
        assert_eq!(start, ToRobot::Start);
        // One more sent before the robot took the stop, arriving after the start.
        robot.send_to_client(FromRobot::Status(status(573, false)), from);
        robot.send_to_client(FromRobot::Status(status(1, true)), from);
        robot
    });
    let first = c.start().expect("the new session's first status");
    let robot = fake.join().expect("fake robot");
    assert_eq!(first.seq, 1);
    assert_eq!(c.state(), State::Streaming);
    assert_eq!(
        c.stats().unexpected,
        4,
        "the stale statuses were dropped and counted"
    );

    // A robot that answers a start only with not-ready statuses has refused it.
    let mut c = Client::bind(ClientConfig {
        robot: robot.addr(),
        local: loopback(),
        reply_timeout: Duration::from_millis(600),
        ..ClientConfig::default()
    })
    .expect("client");
    let fake = std::thread::spawn(move || {
        for _ in 0..3 {
            let (start, from) = robot.recv_as_robot();
            assert_eq!(start, ToRobot::Start);
            robot.send_to_client(FromRobot::Status(status(1, false)), from);
        }
    });
    assert_eq!(c.start(), Err(RobotFault::RobotStopped { seq: 1 }));
    fake.join().expect("fake robot");
}

/// The next status in `fanuc_ucl`'s control loop. In 2.0.2 a wait can wake to nothing (the
/// waiter is woken before the status is queued) or miss its wake-up altogether, and in a
/// control loop a status answered late is a cycle lost for good: so wait in short slices.
fn wait_for_status(ctl: &mut fanuc_ucl::stmo::StmoControlLoop<'_>) {
    use fanuc_ucl::stmo::StreamMotionError;
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        match ctl.wait_for_status(Duration::from_millis(1)) {
            Ok(_) => return,
            Err(StreamMotionError::Timeout) if Instant::now() < deadline => {}
            Err(e) => panic!("no status: {e:?}"),
        }
    }
}

/// A quintic rest-to-rest profile from 0 to 1 over `n` cycles, sampled at cycles 1..=n.
fn quintic(n: usize) -> impl Iterator<Item = f32> {
    (1..=n).map(move |k| {
        let t = k as f64 / n as f64;
        (t.powi(3) * (10.0 - 15.0 * t + 6.0 * t * t)) as f32
    })
}

#[test]
fn fanuc_ucl_driver_streams_joint_trajectories_to_the_virtual_fanuc() {
    use fanuc_ucl::joints::{JointFormat, JointTemplate};
    use fanuc_ucl::stmo::StreamMotionDriver;
    use fanuc_ucl::stmo::proto::MotionCommandPacket;

    let _port = port_60015();
    // A slowish cycle: the control loop below answers from an ordinary test thread on a
    // shared machine, and in fanuc_ucl's control loop a status answered late is lost for good.
    let cfg = Config {
        start_depth: 5,
        cycle: Duration::from_millis(20),
        ..Config::default()
    };
    let mut robot = VirtualFanuc::new(cfg);
    let executed: Arc<Mutex<Vec<[f32; 9]>>> = Arc::default();
    let faults: Arc<Mutex<Vec<(u32, usize, Phase)>>> = Arc::default();
    {
        let (executed, faults) = (executed.clone(), faults.clone());
        robot.set_hook(move |cycle| {
            if let Some(cmd) = cycle.executed {
                executed.lock().expect("lock").push(cmd.target);
            }
            let mut faults = faults.lock().expect("lock");
            if matches!(cycle.phase, Phase::Faulted(_)) && faults.is_empty() {
                let n = executed.lock().expect("lock").len();
                faults.push((cycle.seq, n, cycle.phase));
            }
        });
    }
    let server = Server::spawn(
        tools::devices::virtual_fanuc::default_addr(),
        Clock::RealTime,
        robot,
    )
    .expect("bind 127.0.0.1:60015");

    let mut driver = StreamMotionDriver::new([127, 0, 0, 1], cfg.start_depth as u8, false);
    driver.connect(&[], &[]).expect("connect");
    driver.start(5.0).expect("start");
    let limits = driver.fetch_movement_limits(0).expect("limits");
    let sent = cfg.limits;
    for axis in 0..6 {
        let j = limits.joints[axis].expect("axis reported");
        assert_eq!(
            j.velocity.no_payload[0],
            sent.velocity[axis].to_degrees() as f32
        );
        assert_eq!(
            j.acceleration.max_payload[19],
            sent.acceleration[axis].to_degrees() as f32
        );
        assert_eq!(j.jerk.no_payload[10], sent.jerk[axis].to_degrees() as f32);
    }
    assert_eq!(limits.vmax, 2000);

    let home: [f32; 6] = [0.0, 0.0, 0.0, 0.0, -90.0, 0.0];
    let to_packet = |j: [f32; 6]| {
        MotionCommandPacket::try_from_joints(JointFormat::FanucDeg, JointTemplate::SIX, j)
            .expect("six joints")
    };
    // Batch: J1 0 → 5° over 1.2 s, rest to rest.
    let batch: Vec<[f32; 6]> = quintic(150)
        .map(|s| {
            let mut j = home;
            j[0] += 5.0 * s;
            j
        })
        .collect();
    let handle = driver
        .command_motion(batch.iter().copied().map(to_packet).collect())
        .expect("command_motion");
    handle
        .wait_timeout(Duration::from_secs(10))
        .expect("batch sent");

    // In the loop: answer each status with the next point of a J6 move.
    let base = *batch.last().expect("non-empty");
    let live: Vec<[f32; 6]> = quintic(100)
        .map(|s| {
            let mut j = base;
            j[5] -= 10.0 * s;
            j
        })
        .collect();
    {
        let mut ctl = driver.control_loop().expect("control loop");
        for j in &live {
            wait_for_status(&mut ctl);
            ctl.send_command(to_packet(*j)).expect("send");
        }
    }
    // Let the buffer drain onto the held final point, then stop.
    let last = *live.last().expect("non-empty");
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        let done = executed
            .lock()
            .expect("lock")
            .iter()
            .rev()
            .take(cfg.start_depth + 1)
            .all(|t| t[..6] == last);
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    driver.stop();
    driver.disconnect();

    assert_eq!(
        *faults.lock().expect("lock"),
        vec![],
        "no alarm while streaming"
    );
    // The robot executed exactly the commanded points, in order; between and after the two
    // trajectories only holds of the point reached.
    let executed: Vec<[f32; 6]> = executed
        .lock()
        .expect("lock")
        .iter()
        .map(|t| core::array::from_fn(|i| t[i]))
        .collect();
    let start = executed
        .iter()
        .position(|t| *t == batch[0])
        .expect("batch executed");
    assert_eq!(executed[start..start + batch.len()], batch[..]);
    let mut rest = &executed[start + batch.len()..];
    while rest.first() == Some(&base) {
        rest = &rest[1..];
    }
    assert_eq!(rest[..live.len()], live[..]);
    assert!(rest[live.len()..].iter().all(|t| *t == last));
    let reached = wire::joints_to_wire(&server.robot().joints());
    assert_eq!(reached[..6], last);
    server.shutdown().expect("clean shutdown");
}
