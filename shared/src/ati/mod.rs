//! The ATI F/T CAN OEM protocol (ATI document 9610-05-1030) spoken by the Mini45's
//! CAN board, written once against the `embedded-can` traits so the same driver
//! runs on the HDD's bxCAN and on Linux through `socketcan`.
//!
//! - [`codec`]: identifiers, requests and answers as pure encode/decode functions;
//! - [`session`]: the request/answer logic (read the sensor's description once, then
//!   poll gauges, convert, bias) over any `embedded_can::nb::Can` and a [`Clock`];
//! - [`status`]: the status word that travels with every sample.

pub mod codec;
pub mod session;
pub mod status;

pub use codec::{Answer, Opcode, RawFrame, Request};
pub use session::{Clock, SensorInfo, Session, SessionError};
pub use status::Status;
