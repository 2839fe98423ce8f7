//! The inputs both sides compute on, included by `build.rs` (compiled for x86, where
//! it computes the expected results) and by the Cortex-M4F binary: one definition,
//! so the two cannot drift apart.
use nalgebra::{Matrix4, Matrix6, Rotation3, SMatrix, Vector3};
use shared::ati::Status;
use shared::frames::{Sensor, Tip, Transform};
use shared::gmr::JointGaussian;
use shared::link::{Command, Gap, GapReason, Message, Reading, Sample};

/// Components of the test model (the paper's K).
pub const COMPONENTS: usize = 15;
/// Probe wrenches.
pub const PROBES: usize = 64;
/// Link messages encoded on both sides.
pub const MESSAGES: usize = 4;

/// xorshift32: the same numbers on both sides without a crate.
pub struct Numbers(u32);

impl Numbers {
    /// A generator from a non-zero seed.
    pub fn new(seed: u32) -> Self {
        Self(seed.max(1))
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        lo + (hi - lo) * f64::from(self.0) / 4_294_967_296.0
    }
}

/// A state-varying admittance: 15 dampers spread over the contact-wrench space.
pub fn mixture() -> [JointGaussian; COMPONENTS] {
    let mut n = Numbers::new(2016);
    core::array::from_fn(|_| {
        let mean_wrench = [
            n.uniform(-8.0, 8.0),
            n.uniform(-8.0, 8.0),
            n.uniform(0.0, 30.0),
            n.uniform(-0.3, 0.3),
            n.uniform(-0.3, 0.3),
            n.uniform(-0.05, 0.05),
        ];
        let spread = [4.0, 4.0, 8.0, 0.15, 0.15, 0.03];
        let sigma_w = Matrix6::from_fn(|i, j| if i == j { spread[i] * spread[i] } else { 0.0 });
        let a = SMatrix::<f64, 4, 6>::from_fn(|_, _| n.uniform(-2e-4, 2e-4));
        let mean_velocity = [
            n.uniform(-1e-3, 1e-3),
            n.uniform(-1e-3, 1e-3),
            n.uniform(-5e-3, 5e-3),
            n.uniform(-5e-3, 5e-3),
        ];
        let residual = Matrix4::from_diagonal_element(1e-8);
        JointGaussian::from_admittance(
            1.0 / COMPONENTS as f64,
            mean_wrench,
            &sigma_w,
            &a,
            mean_velocity,
            &residual,
        )
    })
}

/// Probe contact wrenches, tip frame.
pub fn probes() -> [[f32; 6]; PROBES] {
    let mut n = Numbers::new(45);
    core::array::from_fn(|_| {
        let r = [8.0, 8.0, 20.0, 0.3, 0.3, 0.05];
        core::array::from_fn(|j| {
            let offset = if j == 2 { 15.0 } else { 0.0 };
            (offset + n.uniform(-r[j], r[j])) as f32
        })
    })
}

/// Sensor → tip: a 62 mm peg, the sensor mounted 10° about x and 25° about z.
pub fn sensor_to_tip() -> Transform<Sensor, Tip> {
    Transform::new(
        Rotation3::from_euler_angles(0.1745, 0.0, 0.4363),
        Vector3::new(0.0012, -0.0008, -0.062),
    )
}

/// What the board sends, and a command it receives.
pub fn messages() -> [Message; MESSAGES] {
    [
        Message::Sample(Sample {
            seq: 0,
            time_us: 4_294_967_000,
            reading: Reading::Wrench([1.25, -3.5, 17.0, 0.031, -0.0125, 0.002]),
            status: Status::default(),
        }),
        Message::Sample(Sample {
            seq: 123_456,
            time_us: 86_400_000_000,
            reading: Reading::Gauges([312, -145, 77, -508, 230, 19]),
            status: Status(Status::ANY_ERROR.0 | Status::ADC_HIGH.0),
        }),
        Message::Gap(Gap {
            first_seq: 123_457,
            count: 3,
            time_us: 86_400_001_000,
            reason: GapReason::Overrun,
        }),
        Message::Command(Command::SetRate { hz: 1000 }),
    ]
}
