//! Every pin and peripheral choice of the HDD board, in one place: an
//! STM32F4DISCOVERY (STM32F407VG, 8 MHz crystal) with a 3.3 V CAN transceiver and a
//! USB–UART adapter. The rest of the firmware sees only what [`init`] returns.
//!
//! | function | peripheral | pins (Discovery header) |
//! |---|---|---|
//! | Mini45 CAN bus, 1 Mbit/s | CAN1 | PD0 = CAN1_RX, PD1 = CAN1_TX (to the transceiver's RXD/TXD) |
//! | PC link, 1,000,000 Bd 8N1 | USART2 | PA2 = TX (to the adapter's RXD), PA3 = RX (from its TXD) |
//! | bias button | GPIO in | PA0 = the blue user button B1 (active high, board pull-down) |
//! | status LED | GPIO out | PD12 = green LD4 |
//! | sampling timer | TIM3 | update interrupt at the sampling rate |
//! | µs time base | TIM2 | 32-bit free-running at 1 MHz |
//! | watchdog | IWDG | 100 ms |
//!
//! PD0/PD1 rather than PB8/PB9: PB9 carries the on-board audio DAC's I²C pull-up.

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::interrupt::Mutex;
use heapless::Deque;
use stm32f4xx_hal::gpio::{Input, Output, PA0, PD12};
use stm32f4xx_hal::pac::{self, TIM2, TIM3, USART2, interrupt};
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::{Config, Enable, Reset};
use stm32f4xx_hal::serial::{Rx, Serial, Tx};
use stm32f4xx_hal::timer::{CounterUs, Event};
use stm32f4xx_hal::watchdog::IndependentWatchdog;

/// The sensor's CAN base identifier (factory setting).
pub const SENSOR_BASE_ID: u8 = 0x20;
/// Deadline for each sensor answer, µs: a gauge poll is three frames (~0.3 ms at
/// 1 Mbit/s) and must end inside a 1 ms slot.
pub const POLL_TIMEOUT_US: u64 = 600;
/// The PC link's rate: 42 MHz / (16 × 2.625) exactly.
pub const LINK_BAUD: u32 = 1_000_000;
/// bxCAN bit timing for 1 Mbit/s from a 42 MHz APB1: prescaler 3, 14 time quanta
/// (sync 1 + BS1 11 + BS2 2), SJW 1, sample point 85.7 %.
const CAN_BIT_TIMING: u32 = 0x001a_0002;
/// A stuck main loop is reset after this long.
const WATCHDOG_MS: u32 = 100;

/// The Mini45's bus, driven by the shared `Session` through `embedded-can`.
pub type SensorBus = bxcan::Can<stm32f4xx_hal::can::Can<pac::CAN1>>;
/// The PC link's transmit half.
pub type LinkTx = Tx<USART2>;

/// The peripherals the firmware uses, configured.
pub struct Board {
    /// CAN1 to the Mini45, accepting every frame.
    pub bus: SensorBus,
    /// The PC link, transmit side (the receive side feeds [`next_command_byte`]).
    pub link: LinkTx,
    /// The free-running µs counter.
    pub counter: MicrosecondCounter,
    /// The status LED.
    pub led: PD12<Output>,
    /// The bias button.
    pub button: PA0<Input>,
    /// The independent watchdog, started.
    pub watchdog: IndependentWatchdog,
}

/// Slots of the sampling timer since reset (the main loop compares).
static TICKS: AtomicU32 = AtomicU32::new(0);
static SAMPLE_TIMER: Mutex<RefCell<Option<CounterUs<TIM3>>>> = Mutex::new(RefCell::new(None));
static LINK_RX: Mutex<RefCell<Option<Rx<USART2>>>> = Mutex::new(RefCell::new(None));
/// Bytes from the PC, received in the interrupt so none is lost while the main loop
/// polls the sensor; commands are a few bytes a second.
static RX_QUEUE: Mutex<RefCell<Deque<u8, 256>>> = Mutex::new(RefCell::new(Deque::new()));

/// Brings the board up: 168 MHz from the crystal, APB1 42 MHz; every peripheral of
/// the table above. `period_us` is the first sampling period.
pub fn init(period_us: u32) -> Board {
    // Called once at reset: both `take`s succeed.
    let (Some(dp), Some(_cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    let mut rcc = dp.RCC.freeze(
        Config::hse(8.MHz())
            .sysclk(168.MHz())
            .pclk1(42.MHz())
            .pclk2(84.MHz()),
    );
    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpiod = dp.GPIOD.split(&mut rcc);

    let bus = {
        let can = dp.CAN1.can((gpiod.pd1, gpiod.pd0), &mut rcc);
        let mut can = bxcan::Can::builder(can)
            .set_bit_timing(CAN_BIT_TIMING)
            .enable();
        can.modify_filters().enable_bank(
            0,
            bxcan::Fifo::Fifo0,
            bxcan::filter::Mask32::accept_all(),
        );
        can
    };

    let serial = Serial::new(
        dp.USART2,
        (gpioa.pa2, gpioa.pa3),
        stm32f4xx_hal::serial::Config::default().baudrate(LINK_BAUD.bps()),
        &mut rcc,
    );
    let Ok(serial) = serial else {
        panic!("USART2 cannot make {} Bd", LINK_BAUD);
    };
    let (link, mut rx) = serial.split();
    rx.listen();

    let counter = MicrosecondCounter::start(dp.TIM2, &mut rcc);

    let mut sample_timer = dp.TIM3.counter_us(&mut rcc);
    // A period the timer cannot make stays at the previous one (never at reset).
    let _ = sample_timer.start(period_us.micros());
    sample_timer.listen(Event::Update);

    cortex_m::interrupt::free(|cs| {
        SAMPLE_TIMER.borrow(cs).replace(Some(sample_timer));
        LINK_RX.borrow(cs).replace(Some(rx));
    });
    // SAFETY: the handlers below only touch what was moved into the statics above.
    unsafe {
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::TIM3);
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART2);
    }

    Board {
        bus,
        link,
        counter,
        led: gpiod.pd12.into_push_pull_output(),
        button: gpioa.pa0.into_input(),
        watchdog,
    }
}

/// Sampling slots since reset (wraps after 49 days at 1 kHz; callers subtract).
pub fn ticks() -> u32 {
    TICKS.load(Ordering::Acquire)
}

/// Reprograms the sampling timer.
pub fn set_sample_period(period_us: u32) {
    cortex_m::interrupt::free(|cs| {
        if let Some(timer) = SAMPLE_TIMER.borrow(cs).borrow_mut().as_mut() {
            let _ = timer.start(period_us.micros());
        }
    });
}

/// The next byte the PC sent, if any.
pub fn next_command_byte() -> Option<u8> {
    cortex_m::interrupt::free(|cs| RX_QUEUE.borrow(cs).borrow_mut().pop_front())
}

#[interrupt]
fn TIM3() {
    cortex_m::interrupt::free(|cs| {
        if let Some(timer) = SAMPLE_TIMER.borrow(cs).borrow_mut().as_mut() {
            let _ = timer.wait(); // clears the update flag
        }
    });
    TICKS.fetch_add(1, Ordering::AcqRel);
}

#[interrupt]
fn USART2() {
    use embedded_hal_nb::serial::Read;
    cortex_m::interrupt::free(|cs| {
        if let Some(rx) = LINK_RX.borrow(cs).borrow_mut().as_mut() {
            // An overrun or framing error loses bytes; the frame's CRC then rejects
            // the command and the PC sends it again.
            if let Ok(byte) = rx.read() {
                let _ = RX_QUEUE.borrow(cs).borrow_mut().push_back(byte);
            }
        }
    });
}

/// TIM2 as a free-running 32-bit microsecond counter (wraps every 71.6 min; the
/// scheduler extends it with `shared::link::TimestampExtender`).
pub struct MicrosecondCounter {
    tim: TIM2,
}

impl MicrosecondCounter {
    fn start(tim: TIM2, rcc: &mut stm32f4xx_hal::rcc::Rcc) -> Self {
        let prescaler = rcc.clocks.timclk1().raw() / 1_000_000 - 1;
        TIM2::enable(rcc);
        TIM2::reset(rcc);
        tim.psc().write(|w| w.psc().set(prescaler as u16));
        tim.arr().write(|w| w.arr().set(u32::MAX));
        tim.egr().write(|w| w.ug().set_bit()); // load the prescaler now
        tim.cr1().modify(|_, w| w.cen().set_bit());
        Self { tim }
    }

    /// The counter now, µs.
    pub fn raw_us(&self) -> u32 {
        self.tim.cnt().read().bits()
    }
}
