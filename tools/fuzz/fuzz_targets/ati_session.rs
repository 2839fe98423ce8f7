//! The ATI CAN session fed arbitrary frame sequences: each request the session sends
//! releases the next batch of frames from the input (format in `pegctl_fuzz`). It
//! must open or fail with an error, and every poll after must return a sample or an
//! error; nothing may panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pegctl_fuzz::{BASE_ID, FakeBus, StepClock, session_batches};
use shared::ati::Session;

fuzz_target!(|data: &[u8]| {
    let Some((&script, data)) = data.split_first() else {
        return;
    };
    let batches = session_batches(data).len();
    let Ok(mut session) = Session::open(FakeBus::new(data), StepClock::default(), BASE_ID, 2000)
    else {
        return;
    };
    if script & 1 != 0 {
        let _ = session.take_bias(usize::from(script >> 4));
    }
    if script & 2 != 0 {
        let _ = session.select_calibration(script >> 4);
    }
    if script & 4 != 0 {
        let _ = session.adc_voltage(script >> 4);
    }
    // Each poll sends one request and so releases at most one batch.
    for _ in 0..=batches {
        let _ = session.read_wrench();
    }
    let (bus, _) = session.into_parts();
    assert!(bus.sent > 0);
});
