//! What the HDD board and the cell PC must compute identically.
//!
//! The rule that decides what lives here: a thing is in `shared` exactly when both
//! the demonstration device's firmware and the cell PC must compute it bit for bit
//! the same way. Everything is `#![no_std]` and allocation-free, with `f32` on the
//! board path and `f64` only where an offline step (model compilation, the
//! stability check) needs the headroom.
//!
//! | module | what it holds | paper |
//! |---|---|---|
//! | [`frames`] | wrench and twist types tagged with their frame, the rigid transform between frames (the adjoint) | eq. (1) |
//! | [`gmr`] | the float GMR evaluator, compiled from an f64 Gaussian mixture | eqs. (2)–(11) |
//! | [`admittance`] | the feed law and the full 6-D admittance command | §IV |
//! | [`stability`] | the conditions of Theorem 1 on the 6-D embedding, with margins | eqs. (12)–(15) |
//! | [`link`] | the HDD→PC link frames (postcard + CRC-32C + COBS) and 64-bit timestamps | — |
//! | [`ati`] | the ATI F/T CAN OEM protocol: codec, sensor session over `embedded-can`, status word | — |
//! | [`hdd`] | the HDD's sampling scheduler: tick → poll → sample or gap, commands | — |
//!
//! Conventions, stated once (see also `docs/conventions.md`):
//! - SI units everywhere (m, s, N, N·m, rad).
//! - A *contact wrench* is the wrench the environment exerts on the peg, which is
//!   what the F/T sensor reads. In the paper's Theorem 1 this is the wrench error
//!   `w_e = w_d − w` with `w_d = 0` and `w = K_d ẋ` the wrench the robot applies to
//!   a damped environment.
//! - The sensor frame `S` and the tip frame `P` have their z axis along the peg,
//!   pointing from the tip up towards the sensor; the tip sits at `(0, 0, −L)` in
//!   `S`. Insertion therefore moves the peg along −z, and a resisting contact
//!   pushes it along +z (`F_z > 0`), which is the sign the paper's feed law uses.
#![no_std]
#![deny(missing_docs)]

pub mod admittance;
pub mod ati;
pub mod frames;
pub mod gmr;
pub mod hdd;
pub mod link;
pub mod stability;
