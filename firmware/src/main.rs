//! HDD firmware: sample the Mini45 over CAN on every tick of the sampling timer,
//! timestamp, stream `shared::link` frames to the PC, obey its commands.
//!
//! The logic is `shared::hdd::Scheduler` (the virtual HDD in `tools` runs the very
//! same) over the shared driver `shared::ati::Session`; this file is the thin loop
//! around it: commands in, ticks to the scheduler, frames out, LED, watchdog.
#![no_std]
#![no_main]

mod board;

use cortex_m_rt::entry;
use defmt_rtt as _;
use embedded_hal_nb::serial::Write as _;
use heapless::Deque;
use panic_probe as _;
use shared::ati::{Clock, Session};
use shared::hdd::{DEFAULT_RATE_HZ, Effect, Scheduler};
use shared::link::{Command, FrameReader, MAX_FRAME, Message, TimestampExtender, encode};
use stm32f4xx_hal::gpio::PinState;

use board::{Board, LinkTx, MicrosecondCounter};

/// Frames waiting for the UART: 1 KiB is 16 worst-case frames, 16 ms at 1 kHz.
const TX_QUEUE: usize = 1024;
/// A press within this long of the previous one is contact bounce.
const BUTTON_LOCKOUT_US: u64 = 300_000;

/// The UART's transmit queue, drained a byte at a time whenever the transmitter is
/// free, so sending never holds up a poll.
struct Link {
    tx: LinkTx,
    queue: Deque<u8, TX_QUEUE>,
    /// Frames that did not fit: the PC sees their sequence numbers missing.
    dropped: u32,
}

impl Link {
    fn send(&mut self, msg: &Message) {
        let mut frame = [0u8; MAX_FRAME];
        let Ok(n) = encode(msg, &mut frame) else {
            self.dropped += 1; // cannot happen: every message fits MAX_FRAME
            return;
        };
        if self.queue.capacity() - self.queue.len() < n {
            self.dropped += 1;
            defmt::warn!("link queue full: frame dropped ({} so far)", self.dropped);
            return;
        }
        for &b in &frame[..n] {
            let _ = self.queue.push_back(b);
        }
    }

    fn pump(&mut self) {
        while let Some(&b) = self.queue.front() {
            match self.tx.write(b) {
                Ok(()) => {
                    self.queue.pop_front();
                }
                Err(_) => return, // transmitter busy
            }
        }
    }
}

/// The driver's clock: the µs counter, extended; waiting for CAN frames keeps the
/// link flowing.
struct BoardClock {
    counter: MicrosecondCounter,
    extender: TimestampExtender,
    link: Link,
}

impl Clock for BoardClock {
    fn now_us(&mut self) -> u64 {
        self.extender.extend(self.counter.raw_us())
    }
    fn idle(&mut self) {
        self.link.pump();
    }
}

#[entry]
fn main() -> ! {
    let period_us = 1_000_000 / u32::from(DEFAULT_RATE_HZ);
    let Board {
        bus,
        link,
        counter,
        mut led,
        button,
        mut watchdog,
    } = board::init(period_us);
    defmt::info!("HDD firmware: opening the Mini45 session");
    let clock = BoardClock {
        counter,
        extender: TimestampExtender::new(),
        link: Link {
            tx: link,
            queue: Deque::new(),
            dropped: 0,
        },
    };
    let mut session = match Session::open(bus, clock, board::SENSOR_BASE_ID, board::POLL_TIMEOUT_US)
    {
        Ok(s) => s,
        Err(e) => {
            // The bus went with the failed session: blink the fault and let the
            // watchdog reset the board to try again.
            defmt::error!("no sensor session: {}; resetting", defmt::Debug2Format(&e));
            loop {
                led.toggle();
                cortex_m::asm::delay(168_000_000 / 10);
            }
        }
    };
    defmt::info!("sensor {} ready", session.info().serial_str());

    let mut scheduler = Scheduler::new();
    let mut commands = FrameReader::new();
    let mut handled = board::ticks();
    let mut button_was_down = false;
    let mut last_press_us = 0u64;
    loop {
        watchdog.feed();
        while let Some(byte) = board::next_command_byte() {
            match commands.push(byte) {
                Some(Ok(Message::Command(c))) => apply(&mut scheduler, c),
                Some(Ok(_)) => defmt::warn!("a board message from the PC ignored"),
                Some(Err(e)) => defmt::warn!("bad command frame: {}", defmt::Debug2Format(&e)),
                None => {}
            }
        }

        let now_us = session.clock().now_us();
        let button_down = button.is_high();
        if button_down && !button_was_down && now_us - last_press_us > BUTTON_LOCKOUT_US {
            last_press_us = now_us;
            apply(&mut scheduler, Command::Bias);
        }
        button_was_down = button_down;

        let ticks = board::ticks();
        let slots = ticks.wrapping_sub(handled);
        if slots > 0 {
            handled = ticks;
            let raw_us = session.clock().counter.raw_us();
            for msg in scheduler.tick(&mut session, raw_us, slots) {
                session.clock().link.send(&msg);
            }
        }

        led.set_state(PinState::from(scheduler.indicator().led_on(now_us)));
        session.clock().link.pump();
    }
}

fn apply(scheduler: &mut Scheduler, command: Command) {
    match scheduler.command(command) {
        Ok(Effect::SetPeriod { period_us }) => board::set_sample_period(period_us),
        Ok(Effect::None) => {}
        Err(e) => defmt::warn!("command refused: {}", defmt::Debug2Format(&e)),
    }
    defmt::info!("command {}", defmt::Debug2Format(&command));
}
