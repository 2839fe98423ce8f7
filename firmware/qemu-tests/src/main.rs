//! The board's arithmetic on qemu's Cortex-M4F model (`mps2-an386`): the shared
//! GMR compiler and evaluator, the sensor → tip wrench transform and the link
//! encoder, on the inputs of `cases.rs`, checked against the results the same
//! `shared` code computed on x86 in `build.rs`. Then the executed instructions of
//! one GMR evaluation. Exit status (semihosting) 0 when everything matches.
//!
//! Counting instructions: qemu models no DWT cycle counter, but under
//! `-icount shift=0` its virtual clock advances exactly 1 ns per executed
//! instruction, and SysTick counts that clock. The count is calibrated in the same
//! run on a loop of known length (`subs`/`bne`, 2 instructions per turn), so the
//! figure does not depend on the model's SysTick frequency.
#![no_std]
#![no_main]

mod cases;
mod expected {
    include!(concat!(env!("OUT_DIR"), "/expected.rs"));
}

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use cortex_m_semihosting::{debug, hprintln};
use panic_semihosting as _;
use shared::frames::Wrench;
use shared::gmr::CellGmr;
use shared::link::{MAX_FRAME, encode};

/// Largest relative difference accepted: a few f32 roundings (2⁻²⁰ ≈ 9.5e-7).
const REL_TOLERANCE: f32 = 1.0 / (1 << 20) as f32;
/// Evaluations timed together.
const TIMED_EVALUATIONS: u32 = 100;
/// Turns of the calibration loop.
const CALIBRATION_TURNS: u32 = 100_000;

#[derive(Default)]
struct Tally {
    compared: u32,
    bit_exact: u32,
    max_relative: f32,
    failures: u32,
}

impl Tally {
    fn check(&mut self, what: &str, got: f32, want: f32) {
        self.compared += 1;
        if got.to_bits() == want.to_bits() {
            self.bit_exact += 1;
            return;
        }
        let scale = got.abs().max(want.abs()).max(f32::MIN_POSITIVE);
        let rel = (got - want).abs() / scale;
        if rel > self.max_relative {
            self.max_relative = rel;
        }
        if rel.is_nan() || rel > REL_TOLERANCE {
            self.failures += 1;
            hprintln!("MISMATCH {}: M4F {} x86 {}", what, got, want);
        }
    }
}

#[entry]
fn main() -> ! {
    let mut tally = Tally::default();
    let mut failures = 0u32;

    // The evaluator compiled here (f64 compile in software, f32 evaluation on the FPU).
    let Ok(gmr) = CellGmr::compile(&cases::mixture()) else {
        hprintln!("FAIL: the model does not compile on the M4F");
        exit(false);
    };
    let mut model = [0u8; expected::MODEL.len()];
    match postcard::to_slice(&gmr, &mut model) {
        Ok(bytes) if bytes == expected::MODEL => {}
        _ => {
            hprintln!("FAIL: the compiled model differs from x86's");
            failures += 1;
        }
    }

    let probes = cases::probes();
    for (p, want) in probes.iter().zip(&expected::VELOCITY) {
        match gmr.evaluate(&Wrench::from_array(*p)) {
            Ok(v) => v
                .iter()
                .zip(want)
                .for_each(|(g, w)| tally.check("GMR velocity", *g, *w)),
            Err(_) => failures += 1,
        }
    }
    let tip = cases::sensor_to_tip();
    for (p, want) in probes.iter().zip(&expected::TIP_WRENCH) {
        let w = tip.wrench(&Wrench::from_array(*p)).to_array();
        w.iter()
            .zip(want)
            .for_each(|(g, x)| tally.check("tip wrench", *g, *x));
    }
    for (m, want) in cases::messages().iter().zip(&expected::FRAMES) {
        let mut f = [0u8; MAX_FRAME];
        match encode(m, &mut f) {
            Ok(n) if &f[..n] == *want => {}
            _ => {
                hprintln!("FAIL: link frame of {:?} differs from x86's", m);
                failures += 1;
            }
        }
    }
    failures += tally.failures;
    hprintln!(
        "compared {} f32 results with x86: {} bit-exact, max relative difference {:e} (tolerance {:e}); model bytes and {} link frames compared",
        tally.compared,
        tally.bit_exact,
        tally.max_relative,
        REL_TOLERANCE,
        expected::FRAMES.len()
    );

    // Instructions per evaluation.
    let Some(mut syst) = cortex_m::Peripherals::take().map(|p| p.SYST) else {
        exit(false);
    };
    let calibration = elapsed_ticks(&mut syst, || count_down(CALIBRATION_TURNS));
    let wrench = Wrench::from_array(probes[0]);
    let evaluations = elapsed_ticks(&mut syst, || {
        for _ in 0..TIMED_EVALUATIONS {
            let _ = core::hint::black_box(gmr.evaluate(core::hint::black_box(&wrench)));
        }
    });
    let calibration_instructions = 2 * CALIBRATION_TURNS;
    let per_tick = calibration_instructions as f32 / calibration as f32;
    let per_evaluation = evaluations as f32 * per_tick / TIMED_EVALUATIONS as f32;
    hprintln!(
        "instructions: calibration loop {} instructions = {} SysTick ticks ({} per tick); one GMR evaluation (K = {}) = {} instructions",
        calibration_instructions,
        calibration,
        per_tick,
        gmr.len(),
        per_evaluation as u32
    );

    exit(failures == 0);
}

/// SysTick ticks (on qemu's virtual clock) that `f` takes; at most 2²⁴ − 1.
fn elapsed_ticks(syst: &mut SYST, f: impl FnOnce()) -> u32 {
    const RELOAD: u32 = 0x00ff_ffff;
    syst.disable_counter();
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_counter();
    let start = SYST::get_current();
    f();
    let end = SYST::get_current();
    syst.disable_counter();
    start.wrapping_sub(end) & RELOAD
}

/// Exactly `turns` turns of a two-instruction loop.
fn count_down(turns: u32) {
    // SAFETY: touches only the register it is given.
    unsafe {
        core::arch::asm!(
            "1:",
            "subs {n}, {n}, #1",
            "bne 1b",
            n = inout(reg) turns => _,
            options(nomem, nostack),
        );
    }
}

fn exit(success: bool) -> ! {
    debug::exit(if success {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::nop();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    hprintln!("FAIL: HardFault");
    exit(false)
}
