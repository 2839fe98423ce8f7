//! The real cell's sensor: a thread polls the Mini45 every millisecond, between robot
//! cycles, and publishes the newest sample with the time its poll started; the
//! controller reads it with its true age.
//!
//! ```text
//! poller thread:  poll ─▶ publish (sample | fault, poll start) ─▶ sleep to the next 1 ms tick ─▶ poll ...
//! controller:     newest() = the last published: sample with age = now − its poll start,
//!                 Poll(reason) if that poll failed, Silent before the first (or once the thread ended)
//! ```
//! A poll that hangs (a stalled bus, the thread starved) publishes nothing, so the sample
//! the controller sees ages, and the supervisor's age check stops the robot; a poll that
//! fails replaces the sample with its reason at once. The age is counted from the
//! request, so it is never less than the sample's true age.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use embedded_can::nb::Can;
use shared::ati::session::{Clock, Session};

use super::sensor::to_sample;
use super::supervisor::{SensorFault, SensorSample};
use super::trial::SampleSource;

/// The Mini45's rate.
pub const PERIOD: Duration = Duration::from_millis(1);

/// What the poller has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PollerStats {
    /// Polls finished.
    pub polls: u64,
    /// Polls that gave a sample (a flagged status word included).
    pub samples: u64,
    /// Polls that failed.
    pub failures: u64,
    /// Ticks skipped because a poll overran its period.
    pub overruns: u64,
    /// The longest poll, µs.
    pub longest_poll_us: u64,
}

#[derive(Default)]
struct Slot {
    /// The newest poll's result and when it started.
    newest: Option<(Instant, Result<SensorSample, SensorFault>)>,
    stats: PollerStats,
    /// False once the thread has ended.
    running: bool,
}

fn lock(slot: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    slot.lock().unwrap_or_else(|e| e.into_inner())
}

/// A session polled at a fixed period on its own thread.
pub struct Poller<B, C> {
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Session<B, C>>>,
}

impl<B, C> Poller<B, C>
where
    B: Can + Send + 'static,
    C: Clock + Send + 'static,
{
    /// Starts polling `session` (bias already set) every `period`.
    pub fn start(session: Session<B, C>, period: Duration) -> std::io::Result<Self> {
        let slot = Arc::new(Mutex::new(Slot {
            running: true,
            ..Slot::default()
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::Builder::new()
            .name("mini45-poller".into())
            .spawn({
                let (slot, stop) = (slot.clone(), stop.clone());
                move || poll_loop(session, period, &slot, &stop)
            })?;
        Ok(Self {
            slot,
            stop,
            thread: Some(thread),
        })
    }

    /// The polling thread's handle, for its scheduling ([`super::realtime`]); `None`
    /// once stopped.
    pub fn thread(&self) -> Option<libc::pthread_t> {
        use std::os::unix::thread::JoinHandleExt;
        self.thread.as_ref().map(|t| t.as_pthread_t())
    }

    /// The counters so far.
    pub fn stats(&self) -> PollerStats {
        lock(&self.slot).stats
    }

    /// Waits up to `timeout` for the first poll to finish, and returns what it gave.
    pub fn first(&mut self, timeout: Duration) -> Result<SensorSample, SensorFault> {
        let deadline = Instant::now() + timeout;
        loop {
            let newest = self.newest();
            if newest != Err(SensorFault::Silent) || Instant::now() >= deadline {
                return newest;
            }
            std::thread::sleep(PERIOD);
        }
    }

    /// Stops the thread and gives the session back (`None` if the thread panicked).
    pub fn stop(mut self) -> Option<Session<B, C>> {
        self.halt()
    }

    fn halt(&mut self) -> Option<Session<B, C>> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl<B, C> Drop for Poller<B, C> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn poll_loop<B, C>(
    mut session: Session<B, C>,
    period: Duration,
    slot: &Mutex<Slot>,
    stop: &AtomicBool,
) -> Session<B, C>
where
    B: Can,
    C: Clock,
{
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let started = Instant::now();
        let result = session.poll();
        let took = started.elapsed();
        let sample = to_sample(&session, result, 0);
        {
            let mut s = lock(slot);
            s.stats.polls += 1;
            match &sample {
                Ok(_) => s.stats.samples += 1,
                Err(_) => s.stats.failures += 1,
            }
            s.stats.longest_poll_us = s.stats.longest_poll_us.max(took.as_micros() as u64);
            s.newest = Some((started, sample));
        }
        next += period;
        let now = Instant::now();
        if now < next {
            std::thread::sleep(next - now);
        } else {
            // Overran: skip the missed ticks rather than poll in a burst.
            let missed = ((now - next).as_nanos() / period.as_nanos().max(1)) as u32;
            lock(slot).stats.overruns += u64::from(missed);
            next += period * missed;
        }
    }
    lock(slot).running = false;
    session
}

impl<B, C> SampleSource for Poller<B, C> {
    fn newest(&mut self) -> Result<SensorSample, SensorFault> {
        let s = lock(&self.slot);
        match (&s.newest, s.running) {
            (Some((started, Ok(sample))), true) => Ok(SensorSample {
                age_us: started.elapsed().as_micros() as u64,
                ..*sample
            }),
            (Some((_, Err(fault))), true) => Err(*fault),
            (None, _) | (_, false) => Err(SensorFault::Silent),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;
    use std::sync::atomic::AtomicU8;

    use shared::ati::codec::{Answer, FirmwareVersion, RawFrame, Request};
    use shared::ati::session::SessionError;
    use shared::ati::status::Status;

    use super::*;
    use crate::controller::supervisor::{StopReason, Supervisor, SupervisorLimits};
    use crate::sensor::SystemClock;

    const BASE: u8 = 0x20;
    const ANSWER: u8 = 0;
    const SILENT: u8 = 1;
    const STALLED: u8 = 2;
    const FLAGGED: u8 = 3;

    #[derive(Debug)]
    struct NoError;
    impl embedded_can::Error for NoError {
        fn kind(&self) -> embedded_can::ErrorKind {
            embedded_can::ErrorKind::Other
        }
    }

    /// A Mini45 on an in-process bus, answering per `shared::ati::codec` at once:
    /// calibration 1000 counts per N on the diagonal, gauges (100, 200, …, 600). Its
    /// mode (shared, so a test can change it while the poller runs): answer, go silent,
    /// stall (the driver's transmit blocks, as a wedged bus or a starved thread), or
    /// answer with an error flag in the status word.
    struct FakeMini45 {
        mode: Arc<AtomicU8>,
        queue: VecDeque<RawFrame>,
    }

    impl FakeMini45 {
        fn answers(&self, request: Request) -> Vec<Answer> {
            let flagged = self.mode.load(Ordering::SeqCst) == FLAGGED;
            match request {
                Request::ReadFirmwareVersion => vec![Answer::FirmwareVersion(FirmwareVersion {
                    major: 4,
                    minor: 2,
                    build: 1,
                })],
                Request::ReadSerialNumber => vec![Answer::SerialNumber(*b"FT-TEST1")],
                Request::ReadUnits => vec![Answer::Units {
                    force: 2,
                    torque: 3,
                }],
                Request::ReadCountsPerUnit => vec![Answer::CountsPerUnit {
                    force: 1000,
                    torque: 1000,
                }],
                Request::ReadCalibrationRow(row) => (0..3u8)
                    .map(|part| {
                        let c = |j: u8| if j == row { 1.0 } else { 0.0 };
                        Answer::CalibrationPart {
                            part,
                            coefficients: [c(2 * part), c(2 * part + 1)],
                        }
                    })
                    .collect(),
                Request::ReadGauges => vec![
                    Answer::GaugesFirst {
                        status: if flagged { Status(0x8002) } else { Status(0) },
                        gauges: [100, 300, 500],
                    },
                    Answer::GaugesSecond([200, 400, 600]),
                ],
                _ => Vec::new(),
            }
        }
    }

    impl Can for FakeMini45 {
        type Frame = RawFrame;
        type Error = NoError;
        fn transmit(&mut self, frame: &RawFrame) -> nb::Result<Option<RawFrame>, NoError> {
            while self.mode.load(Ordering::SeqCst) == STALLED {
                std::thread::sleep(Duration::from_millis(1));
            }
            if self.mode.load(Ordering::SeqCst) != SILENT
                && let Some(request) = Request::decode(BASE, frame.id, &frame.data)
            {
                let answers = self.answers(request);
                self.queue.extend(answers.iter().map(|a| a.encode(BASE)));
            }
            Ok(None)
        }
        fn receive(&mut self) -> nb::Result<RawFrame, NoError> {
            self.queue.pop_front().ok_or(nb::Error::WouldBlock)
        }
    }

    /// A poller on the fake sensor, its mode handle, with `timeout_us` per answer.
    fn poller(timeout_us: u64) -> (Poller<FakeMini45, SystemClock>, Arc<AtomicU8>) {
        let mode = Arc::new(AtomicU8::new(ANSWER));
        let bus = FakeMini45 {
            mode: mode.clone(),
            queue: VecDeque::new(),
        };
        let session = Session::open(bus, SystemClock::new(), BASE, timeout_us)
            .expect("the fake sensor describes itself");
        (Poller::start(session, PERIOD).expect("thread"), mode)
    }

    fn wait_until(
        p: &mut Poller<FakeMini45, SystemClock>,
        what: impl Fn(&Result<SensorSample, SensorFault>) -> bool,
    ) -> Result<SensorSample, SensorFault> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let n = p.newest();
            if what(&n) || Instant::now() > deadline {
                return n;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    #[test]
    fn it_publishes_converted_samples_and_keeps_polling() {
        let (mut p, _) = poller(2_000);
        let s = p.first(Duration::from_secs(5)).expect("a sample");
        assert_eq!(s.wrench.to_array(), [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(s.status, 0);
        let before = p.stats().polls;
        std::thread::sleep(Duration::from_millis(20));
        let after = p.stats();
        assert!(after.polls > before, "{after:?}");
        assert_eq!(after.failures, 0);
        let session = p.stop().expect("the session comes back");
        assert!(session.stats().samples >= after.samples);
    }

    #[test]
    fn silent_before_the_first_sample_then_the_failed_polls_reason() {
        let (mut p, mode) = {
            let (p, mode) = poller(50_000);
            // Stop it, silence the sensor, and start again: no sample yet.
            let session = p.stop().expect("session");
            mode.store(SILENT, Ordering::SeqCst);
            (Poller::start(session, PERIOD).expect("thread"), mode)
        };
        // The first poll waits 50 ms for an answer that does not come.
        assert_eq!(p.newest(), Err(SensorFault::Silent));
        let failed = wait_until(&mut p, |n| *n != Err(SensorFault::Silent));
        match &failed {
            Err(SensorFault::Poll(reason)) => {
                assert!(matches!(reason, SessionError::Timeout { .. }), "{reason}")
            }
            other => panic!("expected a failed poll, got {other:?}"),
        }
        let supervisor = Supervisor::new(SupervisorLimits::around(&Default::default(), 1.0));
        assert!(matches!(
            supervisor.sample(&failed),
            Err(StopReason::SensorPoll(_))
        ));
        // The sensor answers again: samples again.
        mode.store(ANSWER, Ordering::SeqCst);
        assert!(wait_until(&mut p, |n| n.is_ok()).is_ok());
    }

    #[test]
    fn a_stalled_poller_leaves_a_sample_that_ages_until_the_supervisor_stops_it() {
        let (mut p, mode) = poller(2_000);
        let fresh = p.first(Duration::from_secs(5)).expect("a sample");
        let supervisor = Supervisor::new(SupervisorLimits::around(&Default::default(), 1.0));
        mode.store(STALLED, Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(20));
        let a = p.newest().expect("the last sample, still there");
        std::thread::sleep(Duration::from_millis(20));
        let b = p.newest().expect("the last sample, still there");
        assert!(a.age_us >= 19_000, "{a:?}");
        assert!(b.age_us >= a.age_us + 19_000, "{a:?} then {b:?}");
        assert_eq!(b.wrench, fresh.wrench);
        assert_eq!(
            supervisor.sample(&Ok(b)),
            Err(StopReason::SensorLate { age_us: b.age_us })
        );
        mode.store(ANSWER, Ordering::SeqCst);
        let c = wait_until(&mut p, |n| n.as_ref().is_ok_and(|s| s.age_us < a.age_us));
        assert!(c.is_ok_and(|s| s.age_us < a.age_us), "fresh again");
    }

    #[test]
    fn a_flagged_status_word_reaches_the_supervisor() {
        let (mut p, mode) = poller(2_000);
        mode.store(FLAGGED, Ordering::SeqCst);
        let s = wait_until(&mut p, |n| n.as_ref().is_ok_and(|s| s.status != 0));
        assert_eq!(s.as_ref().map(|s| s.status), Ok(0x8002));
        let supervisor = Supervisor::new(SupervisorLimits::around(&Default::default(), 1.0));
        assert_eq!(
            supervisor.sample(&s),
            Err(StopReason::SensorStatus { status: 0x8002 })
        );
    }
}
