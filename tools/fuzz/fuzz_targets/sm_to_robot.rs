//! Stream Motion packets to the robot, as the virtual FANUC decodes them
//! (`host::stream_motion::wire::ToRobot::decode`): a decoded packet re-encodes to one
//! that decodes to the same value.
#![no_main]

use host::stream_motion::wire::ToRobot;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(packet) = ToRobot::decode(data) {
        let again = ToRobot::decode(packet.encode().as_bytes());
        assert_eq!(again, Ok(packet));
    }
});
