//! The virtual cell: simulated hardware that `pegctl` talks to over the same sockets as the
//! real cell: the virtual FANUC (Stream Motion on UDP), the virtual Mini45 (CAN), the
//! virtual HDD, the peg-hole physics, and the cell that wires them together.

pub mod calibration;
pub mod cell;
pub mod demo;
pub mod demonstrator;
pub mod devices;
pub mod teach;
pub mod tilt;
pub mod trials;
