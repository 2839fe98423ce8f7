//! Helpers for the integration tests: raw UDP peers that speak the wire format directly, to
//! play a misbehaving robot or client.

pub mod deployment;
pub mod run_cell;

use std::net::{SocketAddr, UdpSocket};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use host::stream_motion::wire::{FromRobot, ToRobot};

/// Held by every test that binds the fixed Stream Motion port 60015.
pub fn port_60015() -> MutexGuard<'static, ()> {
    static PORT: Mutex<()> = Mutex::new(());
    PORT.lock().unwrap_or_else(|e| e.into_inner())
}

/// A UDP peer on loopback that sends and receives single packets, with a failure-guard
/// timeout on every receive.
pub struct Peer {
    pub socket: UdpSocket,
}

impl Peer {
    pub fn new() -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind loopback");
        socket
            .set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
        Self { socket }
    }

    pub fn addr(&self) -> SocketAddr {
        self.socket.local_addr().expect("bound")
    }

    pub fn send_to_robot(&self, packet: ToRobot, robot: SocketAddr) {
        self.socket
            .send_to(packet.encode().as_bytes(), robot)
            .expect("send");
    }

    pub fn send_to_client(&self, packet: FromRobot, client: SocketAddr) {
        self.socket
            .send_to(packet.encode().as_bytes(), client)
            .expect("send");
    }

    /// The next datagram as a robot would read it, and its sender.
    pub fn recv_as_robot(&self) -> (ToRobot, SocketAddr) {
        let mut buf = [0u8; 1500];
        let (n, from) = self.socket.recv_from(&mut buf).expect("a packet in time");
        (ToRobot::decode(&buf[..n]).expect("well formed"), from)
    }

    /// The next status from the robot, skipping other replies.
    pub fn recv_status(&self) -> host::stream_motion::wire::Status {
        let mut buf = [0u8; 1500];
        loop {
            let (n, _) = self.socket.recv_from(&mut buf).expect("a status in time");
            if let Ok(FromRobot::Status(s)) = FromRobot::decode(&buf[..n]) {
                return s;
            }
        }
    }
}

impl Default for Peer {
    fn default() -> Self {
        Self::new()
    }
}
