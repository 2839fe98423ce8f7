//! The virtual cell: simulated hardware that `pegctl` talks to over the same sockets as the
//! real cell, in three parts:
//!
//! - `devices`: the virtual FANUC (Stream Motion on UDP), the virtual Mini45 (CAN) and
//!   the virtual HDD (a pty);
//! - `cell`: the peg-hole physics, the robot profiles, the wiring of the physics to the
//!   devices, and the cell file;
//! - `experiment`: the simulated person, teaching, the insertion trials and Table I
//!   (`pegctl demo`).

pub mod cell;
pub mod devices;
pub mod experiment;
