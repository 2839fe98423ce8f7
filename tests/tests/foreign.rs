//! Who may talk to us (docs/reliability.md): during a virtual-cell insertion a third
//! UDP socket floods both the controller's Stream Motion port and the virtual FANUC's
//! with well-formed packets (forged statuses with the sequence number awaited, start,
//! stop and wild motion commands) and malformed ones. The trial must come out bit for
//! bit as without the flood (the cell is lock-step and deterministic), and every
//! foreign datagram must be counted, none acted on.

use std::cell::{Cell, RefCell};
use std::net::{SocketAddr, UdpSocket};
use std::rc::Rc;

use host::controller::Outcome;
use host::stream_motion::wire::{
    Command, DataStyle, FromRobot, LimitKind, LimitRequest, Status, ToRobot,
};
use tools::cell::misalignment::Misalignment;
use tools::cell::physics::sim::{CellConfig, JointParams};
use tools::cell::robot::RobotProfile;
use tools::experiment::trials::{self, CellTrial, Injection, SampleFilter};

/// Stream Motion at 8 ms, the profile these trials were written for.
const J519_8MS: RobotProfile = RobotProfile::J519 {
    cycle: std::time::Duration::from_millis(8),
};

fn trial(injection: Injection) -> CellTrial {
    let cell = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    let start = Misalignment {
        offset: [0.0, 0.0],
        tilt: [0.0, 0.0],
    };
    let gmr = tools::experiment::demo::models::feed_only().expect("the feed-only law");
    trials::run(&gmr, cell, J519_8MS, &start, |_| {}, None, injection).expect("the cell starts")
}

/// Every float of the trace as bits, so equality is bit for bit.
fn trace_bits(t: &CellTrial) -> Vec<u64> {
    let mut out = Vec::new();
    for c in &t.report.trace {
        out.push(c.time.to_bits());
        out.extend(
            c.tip_wrench
                .to_array()
                .iter()
                .map(|x| u64::from(x.to_bits())),
        );
        out.extend(c.twist.iter().map(|x| x.to_bits()));
        out.push(c.depth.to_bits());
    }
    out
}

/// What the flooder sent, by kind and destination.
#[derive(Clone, Copy, Debug, Default)]
struct Sent {
    client_well_formed: u64,
    client_malformed: u64,
    robot_well_formed: u64,
    robot_malformed: u64,
}

/// Well-formed datagrams a stranger sends the controller: a status with the sequence
/// number it awaits (and the next), a version reply, a limit table.
fn to_client(seq: u32) -> Vec<Vec<u8>> {
    let status = |seq| Status {
        seq,
        cartesian: [9e3, -9e3, 9e3, 180.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..Status::default()
    };
    vec![
        FromRobot::Status(status(seq)).encode().as_bytes().to_vec(),
        FromRobot::Status(status(seq.wrapping_add(1)))
            .encode()
            .as_bytes()
            .to_vec(),
        FromRobot::Version(1).encode().as_bytes().to_vec(),
    ]
}

/// Well-formed datagrams a stranger sends the robot: start, a wild last-data motion
/// command with the current sequence number, the queries, stop.
fn to_robot(seq: u32) -> Vec<Vec<u8>> {
    let wild = [90.0, 80.0, -80.0, 170.0, 100.0, 300.0, 0.0, 0.0, 0.0];
    [
        ToRobot::Start,
        ToRobot::Command(Command::motion(seq, DataStyle::Joint, wild, true)),
        ToRobot::VersionRequest,
        ToRobot::PositionRequest,
        ToRobot::LimitRequest(LimitRequest {
            axis: 1,
            kind: LimitKind::Velocity,
        }),
        ToRobot::Stop,
    ]
    .iter()
    .map(|p| p.encode().as_bytes().to_vec())
    .collect()
}

/// Malformed datagrams: empty, garbage, a truncated and an overlong good packet.
fn malformed(good: &[u8], k: u64) -> Vec<Vec<u8>> {
    let garbage: Vec<u8> = (0..(17 + k % 200))
        .map(|i| (i as u8).wrapping_mul(37) ^ k as u8)
        .collect();
    let mut long = good.to_vec();
    long.extend_from_slice(&[0xAB; 7]);
    vec![Vec::new(), garbage, good[..good.len() / 2].to_vec(), long]
}

#[test]
fn a_flood_from_a_third_socket_is_counted_and_changes_nothing() {
    let quiet = trial(Injection::default());
    assert_eq!(
        quiet.report.outcome,
        Outcome::Success,
        "{:?}",
        quiet.report.outcome
    );
    assert_eq!(quiet.link.foreign, 0);
    assert_eq!(quiet.robot.foreign, 0);

    let addrs: Rc<Cell<Option<(SocketAddr, SocketAddr)>>> = Rc::default();
    let sent: Rc<RefCell<Sent>> = Rc::default();
    let stranger = UdpSocket::bind("127.0.0.1:0").expect("binds");
    let on_bind = {
        let addrs = addrs.clone();
        Box::new(move |client: SocketAddr, robot: SocketAddr| addrs.set(Some((client, robot))))
    };
    // Each cycle, before the controller sends its command (so the robot reads the
    // flood first, and the controller reads it before the status it then awaits).
    let filter: SampleFilter = {
        let sent = sent.clone();
        Box::new(move |k, sample| {
            let (client, robot) = addrs.get().expect("bound before the first cycle");
            // The sequence numbers the cell is at: statuses start at 1, one per cycle,
            // after the limit queries; near enough to be plausible, exact or not.
            let seq = k as u32 + 1;
            let mut s = sent.borrow_mut();
            for p in to_client(seq) {
                stranger.send_to(&p, client).expect("sends");
                s.client_well_formed += 1;
            }
            for p in malformed(&to_client(seq)[0], k) {
                stranger.send_to(&p, client).expect("sends");
                s.client_malformed += 1;
            }
            for p in to_robot(seq) {
                stranger.send_to(&p, robot).expect("sends");
                s.robot_well_formed += 1;
            }
            for p in malformed(&to_robot(seq)[1], k) {
                stranger.send_to(&p, robot).expect("sends");
                s.robot_malformed += 1;
            }
            sample
        })
    };
    let flooded = trial(Injection {
        sensor: Some(filter),
        on_bind: Some(on_bind),
        ..Injection::default()
    });
    let sent = *sent.borrow();
    let total = sent.client_well_formed
        + sent.client_malformed
        + sent.robot_well_formed
        + sent.robot_malformed;
    println!(
        "flood: {total} datagrams over {} cycles: to the controller {} well-formed + {} malformed, \
         counted foreign {}; to the robot {} well-formed + {} malformed, counted foreign {} and \
         malformed {}",
        flooded.report.cycles,
        sent.client_well_formed,
        sent.client_malformed,
        flooded.link.foreign,
        sent.robot_well_formed,
        sent.robot_malformed,
        flooded.robot.foreign,
        flooded.robot.malformed,
    );

    // Nothing acted on: the same trial, bit for bit.
    assert_eq!(flooded.report.outcome, quiet.report.outcome);
    assert_eq!(flooded.report.cycles, quiet.report.cycles);
    assert_eq!(flooded.report.depth.to_bits(), quiet.report.depth.to_bits());
    assert_eq!(flooded.true_depth.to_bits(), quiet.true_depth.to_bits());
    assert_eq!(trace_bits(&flooded), trace_bits(&quiet));
    assert_eq!(flooded.robot_commands, quiet.robot_commands);
    assert_eq!(flooded.robot.commands, quiet.robot.commands);
    assert_eq!(flooded.robot.statuses, quiet.robot.statuses);
    assert_eq!(flooded.link.statuses, quiet.link.statuses);
    assert_eq!(flooded.link.commands, quiet.link.commands);
    assert_eq!(flooded.link.malformed, quiet.link.malformed);
    assert_eq!(flooded.link.unexpected, quiet.link.unexpected);

    // Everything counted: the controller drops any datagram not from the robot's
    // address before decoding it; the robot counts a well-formed one from a stranger
    // as foreign and a malformed one as malformed (it decodes first).
    assert!(sent.client_well_formed > 500, "{sent:?}");
    assert_eq!(
        flooded.link.foreign,
        sent.client_well_formed + sent.client_malformed
    );
    assert_eq!(flooded.robot.foreign, sent.robot_well_formed);
    assert_eq!(
        flooded.robot.malformed,
        quiet.robot.malformed + sent.robot_malformed
    );
}
