//! A virtual ATI Mini45 with its CAN OEM board: answers the whole protocol the way
//! the real board does, from a wrench source it is given.
//!
//! What makes it a sensor rather than an echo: a calibration matrix that is not the
//! identity (the driver must invert nothing and multiply correctly), counts per
//! unit, gauge zero offsets (so bias matters), quantisation to 16-bit gauges, noise
//! in gauge counts, saturation at the calibration's range (flagged in the status
//! word), and injectable faults. The protocol logic ([`VirtualMini45::answer`]) is a
//! pure function of the request and the time; [`LoopbackBus`] runs it in-process
//! behind the `embedded-can` traits, and [`serve`] runs it on a SocketCAN interface.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::{Matrix6, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shared::ati::Status;
use shared::ati::codec::{Answer, FirmwareVersion, RawFrame, Request};
use shared::ati::session::Clock;

/// Where the sensor's load comes from: `t_us` is the sensor's time.
pub trait LoadSource: Send {
    /// `[F_x, F_y, F_z, M_x, M_y, M_z]` in N and N·m, sensor frame. A plain f64 array:
    /// the physics' own state, before the sensor rounds it to counts (`shared`'s
    /// `Wrench<Sensor>` is f32 and would round it first).
    fn wrench(&mut self, t_us: u64) -> [f64; 6];
}

impl<F: FnMut(u64) -> [f64; 6] + Send> LoadSource for F {
    fn wrench(&mut self, t_us: u64) -> [f64; 6] {
        self(t_us)
    }
}

/// A fault to inject into gauge answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InjectedFault {
    /// Answer correctly.
    None,
    /// Answer nothing at all (to any request).
    Silence,
    /// Send only the first gauge frame.
    DropSecondFrame,
    /// Send the second gauge frame this many µs after the first.
    DelaySecondFrame(u64),
    /// Send the first gauge frame one byte short.
    CorruptLength,
    /// Send the second frame before the first.
    SwapFrames,
    /// Set these status flags (plus the summary bit).
    ErrorFlags(Status),
}

/// Which gauge answers get the fault: every `every`-th one (1 = all), starting with the
/// `every`-th answer after the plan was set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultPlan {
    /// The fault.
    pub fault: InjectedFault,
    /// Period in gauge answers.
    pub every: u32,
}

impl FaultPlan {
    /// No fault.
    pub const NONE: FaultPlan = FaultPlan {
        fault: InjectedFault::None,
        every: 1,
    };
}

/// The sensor's fixed properties.
#[derive(Clone, Debug, PartialEq)]
pub struct Mini45Config {
    /// CAN base identifier.
    pub base_id: u8,
    /// Serial number, 8 ASCII bytes.
    pub serial: [u8; 8],
    /// Firmware version (≤ 3.7 has no counts-per-unit opcode).
    pub firmware: FirmwareVersion,
    /// Counts per N.
    pub counts_per_force: u32,
    /// Counts per N·m.
    pub counts_per_torque: u32,
    /// Calibration matrix, gauges → counts (row Fx … Tz, column SG0 … SG5).
    pub calibration: [[f32; 6]; 6],
    /// Calibrated range per channel (N, N·m): loads beyond it saturate.
    pub range: [f64; 6],
    /// Gauge readings at zero load.
    pub gauge_offset: [i16; 6],
    /// Standard deviation of gauge noise, in counts.
    pub noise_counts: f64,
    /// Seed for the noise.
    pub seed: u64,
}

/// The gauge noise of a measured Mini45, σ in gauge counts: 3.8 counts through the
/// default calibration ([`Mini45Config::default`]) is σ 57 mN on Fz, 28 mN on Fx and Fy
/// and 1.0 mN·m on the torques (`Σ_j M_ij² σ²` per channel). Measured on an SI-145-5:
/// "σ_Fz ≈ 57 mN, σ_Fx ≈ 15 mN" on one unit, 20 / 19 mN on Fx / Fy on another
/// (docs/cell-parameters.md, "gauge noise in trials"); the force channels take the
/// larger, Fz's, so Fx and Fy are the pessimistic 1.4–1.9× the measured.
pub const MEASURED_GAUGE_NOISE_COUNTS: f64 = 3.8;

impl Default for Mini45Config {
    /// A Mini45 with the SI-145-5 calibration (±145 N, ±290 N axial, ±5 N·m),
    /// full scale at about 20,000 gauge counts, with cross-coupling as a real
    /// bridge arrangement has. Noise off by default.
    fn default() -> Self {
        let range = [145.0, 145.0, 290.0, 5.0, 5.0, 5.0];
        let counts = 1_000_000u32;
        let calibration = std::array::from_fn(|i| {
            let diagonal = range[i] * f64::from(counts) / 20_000.0;
            std::array::from_fn(|j| {
                let coupling = if i == j {
                    1.0
                } else {
                    0.08 * ((i * 7 + j * 3) % 5) as f64 - 0.16
                };
                (diagonal * coupling) as f32
            })
        });
        Self {
            base_id: 0x20,
            serial: *b"FT24601 ",
            firmware: FirmwareVersion {
                major: 4,
                minor: 1,
                build: 7,
            },
            counts_per_force: counts,
            counts_per_torque: counts,
            calibration,
            range,
            gauge_offset: [312, -145, 77, -508, 230, 19],
            noise_counts: 0.0,
            seed: 1,
        }
    }
}

impl Mini45Config {
    /// The largest error in channel `i` (N or N·m) that rounding every gauge to a whole
    /// count can cause, through row `i` of the calibration: `Σ_j |M_ij| · ½ / counts`.
    pub fn quantisation(&self, i: usize) -> f64 {
        let counts = if i < 3 {
            self.counts_per_force
        } else {
            self.counts_per_torque
        };
        self.calibration[i]
            .iter()
            .map(|m| f64::from(m.abs()))
            .sum::<f64>()
            * 0.5
            / f64::from(counts)
    }
}

/// The virtual sensor.
pub struct VirtualMini45 {
    config: Mini45Config,
    /// counts → gauges: the inverse of the calibration matrix, in f64.
    inverse: Matrix6<f64>,
    source: Box<dyn LoadSource>,
    faults: Arc<Mutex<FaultPlan>>,
    gauge_answers: u64,
    rng: StdRng,
    selected_calibration: u8,
}

/// A reply: send `frame` `delay_us` after the request arrived.
pub type Reply = (u64, RawFrame);

impl VirtualMini45 {
    /// A sensor with `config`, loaded by `source`. `None` if the calibration matrix is
    /// singular (no real sensor has one).
    pub fn new(config: Mini45Config, source: Box<dyn LoadSource>) -> Option<Self> {
        let m = Matrix6::from_fn(|i, j| f64::from(config.calibration[i][j]));
        let inverse = m.try_inverse()?;
        let rng = StdRng::seed_from_u64(config.seed);
        Some(Self {
            config,
            inverse,
            source,
            faults: Arc::new(Mutex::new(FaultPlan::NONE)),
            gauge_answers: 0,
            rng,
            selected_calibration: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Mini45Config {
        &self.config
    }

    /// A handle to change the fault plan while the sensor runs.
    pub fn faults(&self) -> Arc<Mutex<FaultPlan>> {
        self.faults.clone()
    }

    /// The gauges the board would report for a load (before noise), and the status
    /// flags saturation sets.
    pub fn gauges_for(&self, wrench: &[f64; 6]) -> ([i16; 6], Status) {
        self.gauges_with_noise(wrench, &[0.0; 6])
    }

    fn gauges_with_noise(&self, wrench: &[f64; 6], noise: &[f64; 6]) -> ([i16; 6], Status) {
        let mut status = 0u16;
        let c = &self.config;
        let counts = Vector6::from_fn(|i, _| {
            let r = c.range[i];
            let load = wrench[i].clamp(-r, r);
            if wrench[i] > r {
                status |= Status::ADC_HIGH.0;
            } else if wrench[i] < -r {
                status |= Status::ADC_LOW.0;
            }
            let per_unit = if i < 3 {
                c.counts_per_force
            } else {
                c.counts_per_torque
            };
            load * f64::from(per_unit)
        });
        let g = self.inverse * counts;
        let gauges = std::array::from_fn(|j| {
            let raw = (g[j] + f64::from(c.gauge_offset[j]) + noise[j]).round();
            if raw > f64::from(i16::MAX) || raw < f64::from(i16::MIN) {
                status |= if raw > 0.0 {
                    Status::ADC_HIGH.0
                } else {
                    Status::ADC_LOW.0
                };
            }
            raw.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
        });
        if status != 0 {
            status |= Status::ANY_ERROR.0;
        }
        (gauges, Status(status))
    }

    /// The frames the board sends in answer to `frame`, arriving at sensor time `t_us`.
    pub fn answer(&mut self, frame: &RawFrame, t_us: u64) -> Vec<Reply> {
        let plan = *self.faults.lock().unwrap_or_else(|e| e.into_inner());
        if plan.fault == InjectedFault::Silence {
            return Vec::new();
        }
        let c = &self.config;
        let reply = |a: Answer| (20, a.encode(c.base_id));
        let Some(request) = Request::decode(c.base_id, frame.id, &frame.data) else {
            return Vec::new(); // not for us, or not a request: a real board ignores it
        };
        match request {
            Request::ReadGauges => self.gauge_answer(t_us, plan),
            Request::ReadCalibrationRow(row) if row < 6 => {
                let r = c.calibration[usize::from(row)];
                (0..3u8)
                    .map(|part| {
                        let j = usize::from(part) * 2;
                        let (d, f) = reply(Answer::CalibrationPart {
                            part,
                            coefficients: [r[j], r[j + 1]],
                        });
                        (d + u64::from(part) * 10, f)
                    })
                    .collect()
            }
            Request::ReadCalibrationRow(_) => Vec::new(),
            Request::ReadSerialNumber => vec![reply(Answer::SerialNumber(c.serial))],
            Request::SelectCalibration(i) if i < 16 => {
                self.selected_calibration = i;
                vec![reply(Answer::CalibrationSelected(i))]
            }
            Request::SelectCalibration(_) => Vec::new(),
            Request::ReadCountsPerUnit if c.firmware.has_counts_per_unit() => {
                vec![reply(Answer::CountsPerUnit {
                    force: c.counts_per_force,
                    torque: c.counts_per_torque,
                })]
            }
            Request::ReadCountsPerUnit => Vec::new(), // firmware ≤ 3.7 does not know it
            Request::ReadUnits => vec![reply(Answer::Units {
                force: 2,
                torque: 3,
            })],
            Request::ReadAdcVoltage(i) => vec![reply(Answer::AdcVoltage(2500 + u16::from(i)))],
            Request::ReadFirmwareVersion => vec![reply(Answer::FirmwareVersion(c.firmware))],
            Request::Reset | Request::SetBaseId(_) | Request::SetBaudRate(_) => Vec::new(),
        }
    }

    fn gauge_answer(&mut self, t_us: u64, plan: FaultPlan) -> Vec<Reply> {
        self.gauge_answers += 1;
        let faulty = plan.fault != InjectedFault::None
            && self
                .gauge_answers
                .is_multiple_of(u64::from(plan.every.max(1)));
        let wrench = self.source.wrench(t_us);
        let sigma = self.config.noise_counts;
        let noise: [f64; 6] = std::array::from_fn(|_| {
            if sigma > 0.0 {
                gaussian(&mut self.rng) * sigma
            } else {
                0.0
            }
        });
        let (g, mut status) = self.gauges_with_noise(&wrench, &noise);
        if let (true, InjectedFault::ErrorFlags(flags)) = (faulty, plan.fault) {
            status = Status(status.0 | flags.0 | Status::ANY_ERROR.0);
        }
        let base = self.config.base_id;
        let first = Answer::GaugesFirst {
            status,
            gauges: [g[0], g[2], g[4]],
        }
        .encode(base);
        let second = Answer::GaugesSecond([g[1], g[3], g[5]]).encode(base);
        if !faulty {
            return vec![(20, first), (30, second)];
        }
        match plan.fault {
            InjectedFault::DropSecondFrame => vec![(20, first)],
            InjectedFault::DelaySecondFrame(us) => vec![(20, first), (20 + us, second)],
            InjectedFault::CorruptLength => vec![
                (20, RawFrame::standard(first.id, &first.data[..7])),
                (30, second),
            ],
            InjectedFault::SwapFrames => vec![(20, second), (30, first)],
            InjectedFault::ErrorFlags(_) | InjectedFault::None | InjectedFault::Silence => {
                vec![(20, first), (30, second)]
            }
        }
    }
}

/// Standard normal by Box–Muller.
fn gaussian(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Simulated time in µs, shared between a [`LoopbackBus`] and the session that uses
/// it; idling advances it, so a poll loop runs as fast as the CPU allows and the
/// same run gives the same result.
#[derive(Clone, Debug, Default)]
pub struct SimClock(Arc<AtomicU64>);

impl SimClock {
    /// Moves time forward.
    pub fn advance(&self, us: u64) {
        self.0.fetch_add(us, Ordering::SeqCst);
    }

    /// Moves time forward to `t_us` (never back).
    pub fn advance_to(&self, t_us: u64) {
        self.0.fetch_max(t_us, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now_us(&mut self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
    fn idle(&mut self) {
        self.advance(5);
    }
}

/// The virtual sensor behind the `embedded-can` traits, in-process: what the driver
/// transmits is answered by the sensor, with the answers' delays on a [`SimClock`].
pub struct LoopbackBus {
    sensor: VirtualMini45,
    clock: SimClock,
    queue: VecDeque<(u64, RawFrame)>,
}

impl LoopbackBus {
    /// Puts `sensor` on an in-process bus timed by `clock`.
    pub fn new(sensor: VirtualMini45, clock: SimClock) -> Self {
        Self {
            sensor,
            clock,
            queue: VecDeque::new(),
        }
    }
}

/// The in-process bus never fails; its error type is uninhabited in practice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NoBusError;

impl std::fmt::Display for NoBusError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("in-process bus error")
    }
}

impl std::error::Error for NoBusError {}

impl embedded_can::Error for NoBusError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

impl embedded_can::nb::Can for LoopbackBus {
    type Frame = RawFrame;
    type Error = NoBusError;

    fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, NoBusError> {
        let now = self.clock.0.load(Ordering::SeqCst);
        let mut replies = self.sensor.answer(frame, now);
        replies.sort_by_key(|(delay, _)| *delay);
        for (delay, f) in replies {
            self.queue.push_back((now + delay, f));
        }
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, NoBusError> {
        let now = self.clock.0.load(Ordering::SeqCst);
        match self.queue.front() {
            Some((at, _)) if *at <= now => self
                .queue
                .pop_front()
                .map(|(_, f)| f)
                .ok_or(nb::Error::WouldBlock),
            _ => Err(nb::Error::WouldBlock),
        }
    }
}

/// A test load at `t` seconds: a different slow sine on each channel, forces up to
/// ±40 N and torques up to ±0.3 N·m, inside the Mini45's range (the driver tests'
/// signal, in-process and over vcan).
pub fn test_load(t: f64) -> [f64; 6] {
    let s = |f: f64, a: f64| a * (std::f64::consts::TAU * f * t).sin();
    [
        s(0.7, 20.0),
        s(1.3, -15.0),
        10.0 + s(0.4, 30.0),
        s(0.9, 0.3),
        s(1.1, -0.25),
        s(0.5, 0.1),
    ]
}

/// Converts between the codec's frame and SocketCAN's.
pub fn to_socketcan(f: &RawFrame) -> Option<socketcan::CanFrame> {
    use embedded_can::Frame as _;
    socketcan::CanFrame::new(embedded_can::StandardId::new(f.id)?, &f.data)
}

/// The codec's view of a SocketCAN data frame with a standard id; `None` otherwise.
pub fn from_socketcan(f: &socketcan::CanFrame) -> Option<RawFrame> {
    use embedded_can::Frame as _;
    match (f.id(), f.is_remote_frame()) {
        (embedded_can::Id::Standard(id), false) => Some(RawFrame::standard(id.as_raw(), f.data())),
        _ => None,
    }
}

/// Reply delays shorter than this are not slept on the socket (see [`serve`]).
const MIN_SLEEP_US: u64 = 500;

/// Runs the sensor on a SocketCAN interface (`vcan0`, `can0`) until `stop` is set:
/// every request is answered after its delays in real time. Returns the number of
/// requests answered.
pub fn serve(
    mut sensor: VirtualMini45,
    interface: &str,
    stop: Arc<AtomicBool>,
) -> std::io::Result<u64> {
    use socketcan::{CanSocket, Socket};
    let socket = CanSocket::open(interface)?;
    socket.set_read_timeout(Duration::from_millis(20))?;
    let start = Instant::now();
    let mut answered = 0u64;
    while !stop.load(Ordering::SeqCst) {
        let frame = match socket.read_frame() {
            Ok(f) => f,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e),
        };
        let Some(raw) = from_socketcan(&frame) else {
            continue;
        };
        let arrived = Instant::now();
        let t_us = arrived.duration_since(start).as_micros() as u64;
        let mut replies = sensor.answer(&raw, t_us);
        if replies.is_empty() {
            continue;
        }
        replies.sort_by_key(|(delay, _)| *delay);
        for (delay, reply) in replies {
            // The board's own tens of µs are not worth a sleep (one costs far more,
            // especially under emulation); injected delays are.
            if delay >= MIN_SLEEP_US {
                let due = arrived + Duration::from_micros(delay);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            if let Some(f) = to_socketcan(&reply) {
                socket.write_frame_insist(&f)?;
            }
        }
        answered += 1;
    }
    Ok(answered)
}
