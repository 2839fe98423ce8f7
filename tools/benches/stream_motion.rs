//! Stream Motion over loopback: the client against the virtual FANUC.
//!
//! Prints the round-trip latency per cycle (from the client's `send`, its checks included, to
//! the next status received; lock-step clock), the lock-step speed in cycles per second, and the real-time clock's status period.
//! Run: `cargo bench -p tools --bench stream_motion`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use host::stream_motion::profile::{Bounds, LinearMove};
use host::stream_motion::wire;
use host::stream_motion::{Client, ClientConfig, State, Target};
use nalgebra::{Isometry3, Translation3};
use tools::devices::virtual_fanuc::{Clock, Config, Server, VirtualFanuc};

const LOCK_STEP_CYCLES: usize = 20_000;
const REAL_TIME_CYCLES: usize = 500;

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn client(server: &Server) -> Client {
    Client::bind(ClientConfig {
        robot: server.local_addr(),
        local: SocketAddr::from(([127, 0, 0, 1], 0)),
        status_timeout: Duration::from_secs(2),
        ..ClientConfig::default()
    })
    .expect("bind client")
}

/// Streams `cycles` Cartesian targets, 30 mm moves back and forth, and returns the time
/// from each `send` to the status after it, and the time between statuses.
fn stream(server: &Server, cycles: usize) -> (Vec<Duration>, Vec<Duration>) {
    let mut c = client(server);
    c.fetch_limits().expect("limits");
    let first = c.start().expect("start");
    let home = wire::pose_from_wire(&first.cartesian);
    let away = Translation3::new(0.0, 0.03, -0.02) * home;
    let b = Bounds {
        speed: 0.2,
        acceleration: 1.0,
        jerk: 10.0,
    };
    let legs: [Isometry3<f64>; 2] = [away, home];
    let dt = 0.008;
    let (mut leg, mut t) = (0, 0.0);
    let mut mv = LinearMove::new(home, away, b, b);
    let mut round_trips = Vec::with_capacity(cycles);
    let mut periods = Vec::with_capacity(cycles);
    let mut last_status = Instant::now();
    for i in 0..cycles {
        t += dt;
        if t > mv.duration() {
            leg ^= 1;
            mv = LinearMove::new(legs[leg ^ 1], legs[leg], b, b);
            t = 0.0;
        }
        let last = i + 1 == cycles;
        let pose = mv.at(t);
        // From the start of the answer (the client's checks, IK included) to the next status.
        let sent = Instant::now();
        c.send(Target::Cartesian(pose), last).expect("send");
        c.next_status().expect("status");
        let now = Instant::now();
        round_trips.push(now - sent);
        periods.push(now - last_status);
        last_status = now;
    }
    while c.state() == State::Finishing {
        c.next_status().expect("finishing");
    }
    let _ = c.stop();
    (round_trips, periods)
}

fn main() {
    let lock_step = Server::spawn(
        SocketAddr::from(([127, 0, 0, 1], 0)),
        Clock::LOCK_STEP,
        VirtualFanuc::new(Config::default()),
    )
    .expect("server");
    let started = Instant::now();
    let (mut rtt, _) = stream(&lock_step, LOCK_STEP_CYCLES);
    let elapsed = started.elapsed();
    rtt.sort();
    let rate = LOCK_STEP_CYCLES as f64 / elapsed.as_secs_f64();
    println!(
        "lock-step round trip (send() -> next status received), {} cycles: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        LOCK_STEP_CYCLES,
        percentile(&rtt, 0.50).as_secs_f64() * 1e6,
        percentile(&rtt, 0.99).as_secs_f64() * 1e6,
        rtt[rtt.len() - 1].as_secs_f64() * 1e6,
    );
    println!(
        "lock-step speed: {rate:.0} cycles/s ({:.0}x real time at 8 ms), including fetch_limits and start",
        rate * 0.008
    );
    drop(lock_step);

    let real_time = Server::spawn(
        SocketAddr::from(([127, 0, 0, 1], 0)),
        Clock::RealTime,
        VirtualFanuc::new(Config::default()),
    )
    .expect("server");
    let (_, mut periods) = stream(&real_time, REAL_TIME_CYCLES);
    periods.remove(0);
    let slow: Vec<_> = periods
        .iter()
        .enumerate()
        .filter(|(_, p)| p.as_millis() > 12)
        .map(|(i, p)| (i, p.as_micros(), periods[i + 1].as_micros()))
        .collect();
    eprintln!("DEBUG slow {slow:?}");
    periods.sort();
    println!(
        "real-time status period (8 ms nominal), {} cycles: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        periods.len(),
        percentile(&periods, 0.50).as_secs_f64() * 1e3,
        percentile(&periods, 0.99).as_secs_f64() * 1e3,
        periods[periods.len() - 1].as_secs_f64() * 1e3,
    );
}
