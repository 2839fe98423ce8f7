//! The simulated devices `pegctl` talks to over the same sockets as the real cell's:
//! the FANUC controller (Stream Motion on UDP, binary `cellsim`), the ATI Mini45 (CAN,
//! binary `virtual-mini45`) and the HDD board (its link frames on a pty, binary
//! `virtual-hdd`). None of them knows the physics: a load source or a hook is given.

pub mod virtual_fanuc;
pub mod virtual_hdd;
pub mod virtual_mini45;
