//! The virtual cell: simulated hardware that `pegctl` talks to over the same sockets as the
//! real cell. So far the virtual FANUC (Stream Motion on UDP).

pub mod hdd;
pub mod cell;
pub mod mini45;
pub mod physics;
pub mod virtual_fanuc;
