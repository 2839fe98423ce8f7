//! Stream Motion packets from the robot, as the controller's client decodes them
//! (`host::stream_motion::wire::FromRobot::decode`): a decoded packet re-encodes to
//! one that decodes to the same value.
#![no_main]

use host::stream_motion::wire::FromRobot;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(packet) = FromRobot::decode(data) {
        let again = FromRobot::decode(packet.encode().as_bytes());
        assert_eq!(again, Ok(packet));
    }
});
